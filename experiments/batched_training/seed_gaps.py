"""Same-SoC gap to DP of trained runs on their test cycles, per seed and as mean with a 95 % t-interval.

    python experiments/batched_training/seed_gaps.py "default=RUN0,RUN1,RUN2" "paper state=RUN0,RUN1,RUN2"

Each argument is ``label=run_dir,run_dir,...``; every run dir holds the ``metrics.json`` of a
``phev-marl train`` run (its kept policy's test-cycle results, ``eval``, from SoC 0.28).
"""

from __future__ import annotations

import json
import statistics
import sys



def main(argv: list[str]) -> None:
    from phev_marl.analysis.stats import mean_ci
    from phev_marl.train.results import _baselines

    for arg in argv:
        label, dirs = arg.split("=", 1)
        runs = [d for d in dirs.split(",") if d]
        gaps: dict[str, list[float]] = {}
        print(label)
        for d in runs:
            m = json.load(open(f"{d}/metrics.json"))
            _, g = _baselines(list(m["eval"]), float(m["eval_initial_soc"]), "immd_phev", m["eval"], "run")
            for c, v in g["run"].items():
                gaps.setdefault(c, []).append(v)
            print(f"  {d}: kept episode {m['best_episode']}; " + "; ".join(
                f"{c} {g['run'][c]:.1f} % (SoC error {m['eval'][c]['soc_error_pct']:.1f} %)" for c in g["run"]))
        for c, v in gaps.items():
            ci = mean_ci(v)
            print(f"  {c}: mean {ci.mean:.1f} % [{ci.low:.1f}, {ci.high:.1f}], median {statistics.median(v):.1f} %")


if __name__ == "__main__":
    main(sys.argv[1:])
