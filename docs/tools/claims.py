"""The verdicts of docs/reproduction.md on the paper's claims, from the five study sweeps.

    python docs/tools/claims.py critic_depth=multirun/critic_depth learning_rate=multirun/learning_rate \
        ou_noise=multirun/ou_noise relevance_ratio=multirun/relevance_ratio systems=multirun/systems

Prints one Markdown bullet per claim with the interval that decides it. Every number is read from
the sweeps with the report's own readers and statistics (``phev_marl.analysis``): the same-SoC gap
to DP and the SoC-corrected fuel on UDDS and WLTC, the per-seed sensitivity levels ``L_s`` of
eq. 27. A sweep not given is reported as "not run".

Rules: "X is best" (``verdict_best``: Welch intervals against every other setting, Bonferroni);
"A beats B" (``verdict_compare``: Welch interval of the difference of means); "group G has the
largest / smallest L_s": holds when G's per-seed L_s interval lies entirely above (below) those of
the other groups, does not hold when it lies entirely below (above) one of them, otherwise not
distinguishable.
"""

from __future__ import annotations

import sys

from phev_marl.analysis.sensitivity import group_sensitivity
from phev_marl.analysis.stats import verdict_best, verdict_compare
from phev_marl.analysis.sweep import read_sweep

CYCLES = ("udds", "wltc")


def _vals(sweep, ind: str, cycle: str) -> dict[str, list[float]]:
    return {lab: [j.indicator(ind, cycle) for j in jobs if j.ok] for lab, jobs in sweep.settings().items()}


def _word(v, claimed: str | None) -> str:
    """``holds`` when the verdict is settled for ``claimed``, ``does not hold`` when settled otherwise."""
    return "holds" if v.settled and v.leader == claimed else "does not hold" if v.settled else "not distinguishable"


def _label(sweep, key: str, value: str) -> str:
    for lab in sweep.settings():
        if lab.endswith(f"{key}={value}") or f"{key}={value}," in lab:
            return lab
    raise KeyError(f"{key}={value} is not a setting of {sweep.name}: {list(sweep.settings())}")


def _ls_claim(groups: dict, name: str, ind: str, largest: bool) -> str:
    g = groups[name].indicators[ind].ls_per_seed
    others = {k: v.indicators[ind].ls_per_seed for k, v in groups.items() if k != name}
    text = ", ".join(f"{k} {v.mean:.1f} [{v.low:.1f}, {v.high:.1f}]" for k, v in others.items())
    if largest:
        holds = all(g.low > o.high for o in others.values())
        fails = any(g.high < o.low for o in others.values())
    else:
        holds = all(g.high < o.low for o in others.values())
        fails = any(g.low > o.high for o in others.values())
    verdict = "**holds**" if holds else "**does not hold**" if fails else "**not distinguishable**"
    return (f"{verdict}: per-seed L_s of {ind.upper()} for {name} {g.mean:.1f} % [{g.low:.1f}, {g.high:.1f}] "
            f"against {text}")


def main(argv: list[str]) -> int:
    dirs = dict(a.split("=", 1) for a in argv)
    sw = {k: read_sweep(v) for k, v in dirs.items()}
    out: list[str] = []

    rr = sw.get("relevance_ratio")
    if rr is None:
        out.append("- *R_rel = 0.2 is best*: not run.")
    else:
        r02 = _label(rr, "env.relevance_ratio", "0.2")
        for c in CYCLES:
            v = verdict_best(_vals(rr, "gap", c), higher_is_better=False, what=f"same-SoC gap to DP on {c}")
            out.append(f"- *R_rel = 0.2 is best* (same-SoC gap on {c.upper()}): "
                       f"**{_word(v, r02)}**. {v.text}")
        rew = {lab: [j.reward_stats()["total"][0] for j in jobs if j.ok] for lab, jobs in rr.settings().items()}
        v = verdict_best(rew, higher_is_better=True, what="average total episode reward (the paper's Table 7 metric)")
        out.append(f"- *R_rel = 0.2 is best* on the paper's own metric, the average reward: "
                   f"**{_word(v, r02)}**. "
                   f"{v.text} (The reward's scale grows with R_rel, which weights the global term, so this metric "
                   "favours small R_rel by construction.)")

    groups = {}
    for name in ("critic_depth", "learning_rate", "ou_noise"):
        if name in sw:
            groups[name] = group_sensitivity(sw[name])
    if len(groups) == 3:
        out.append("- *Critic depth has the largest L_s among the hyperparameters* (FE, UDDS): "
                   + _ls_claim(groups, "critic_depth", "fe", largest=True) + ".")
        out.append("- The paper's own reading of Table 6, *the learning rate has the largest L_s* (FE, UDDS): "
                   + _ls_claim(groups, "learning_rate", "fe", largest=True) + ".")
        out.append("- *OU noise matters least* (FE, UDDS): " + _ls_claim(groups, "ou_noise", "fe", largest=False) + ".")
        out.append("- On CT: critic depth " + _ls_claim(groups, "critic_depth", "ct", largest=True)
                   + "; CE: undefined (no job converged).")
    else:
        missing = [n for n in ("critic_depth", "learning_rate", "ou_noise") if n not in groups]
        out.append(f"- *Critic depth has the largest L_s*, *OU noise matters least*: not judged ({', '.join(missing)} "
                   "not run).")

    lr = sw.get("learning_rate")
    if lr is None:
        out.append("- *The learning-rate ranking of Table 3*: not run.")
    else:
        key = "agent/lr"
        g21, g22, g23, g25 = (_label(lr, key, g) for g in ("g2_1", "g2_2", "g2_3", "g2_5"))
        for c in CYCLES:
            v = verdict_best(_vals(lr, "gap", c), higher_is_better=False, what=f"same-SoC gap to DP on {c}")
            out.append(f"- *Group 2.3 (actor 1e-4, critic 1e-3) is best* (same-SoC gap on {c.upper()}): "
                       f"**{_word(v, g23)}**. {v.text}")
            for other in (g21, g25):
                ind, what = "gap", f"the same-SoC gap on {c}"
                vals = _vals(lr, ind, c)
                if not any(v == v for v in vals[other]):  # no DP path to its end SoC (e.g. charged to the window top)
                    ind, what = "fe", f"SoC-corrected fuel on {c} (the same-SoC gap is undefined: no DP path to its end SoC)"
                    vals = _vals(lr, ind, c)
                vc = verdict_compare(vals[g22], vals[other], name_a=g22, name_b=other, higher_is_better=False,
                                     what=what)
                out.append(f"- *Group 2.2 (1e-3 / 1e-3) beats {other.split('=')[-1]}* ({c.upper()}): "
                           f"**{_word(vc, g22)}**. {vc.text}")

    sy = sw.get("systems")
    if sy is None:
        out.append("- *Multi-agent beats single-agent*: not run.")
    else:
        for c in CYCLES:
            vals = _vals(sy, "gap", c)
            vc = verdict_compare(vals["agent=iddpg"], vals["agent=single"], name_a="multi-agent (IDDPG)",
                                 name_b="single-agent", higher_is_better=False, what=f"the same-SoC gap on {c}")
            out.append(f"- *Multi-agent beats single-agent* ({c.upper()}): "
                       f"**{_word(vc, 'multi-agent (IDDPG)')}**. {vc.text}")
    print("\n".join(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
