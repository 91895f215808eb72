"""Where the training time goes, and the wall time of the default training (a benchmark, not a test).

    PYTHONPATH=. python benchmarks/bench_train.py            # component costs (about 1 minute)
    PYTHONPATH=. python benchmarks/bench_train.py --full     # + the default `phev-marl train` run

Prints: the raw PettingZoo env step, the step through TorchRL's PettingZooWrapper (+ transforms),
the exploration policy forward, collector frames/s (no learning), replay-buffer sampling, one DDPG
update (batch 64, both agents), one evaluation on UDDS + WLTC, and, with ``--full``, the default
training's wall time, frames/s and final evaluation. Numbers depend on the machine's load: run it on
an idle machine and report the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import numpy as np
import torch


def _per_call(fn, n: int) -> float:
    fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def components(system: str) -> None:
    from omegaconf import OmegaConf
    from torchrl.collectors import Collector

    from phev_marl.envs import multimode_phev_v0
    from phev_marl.sim import simulate
    from phev_marl.train.config import TrainConfig
    from phev_marl.train.learners import build_learner
    from phev_marl.train.policy import controller_from_learner

    torch.manual_seed(0)
    cfg = OmegaConf.structured(TrainConfig)
    cfg.agent.system = system
    learner = build_learner(cfg)
    print(f"== {system} (agents: {', '.join(learner.agents)}), torch threads {torch.get_num_threads()}")

    if system == "multi":
        raw = multimode_phev_v0.parallel_env()
        raw.reset(seed=0)
        act = {"mg1": np.array([0.2], np.float32), "mg2": np.array([1.0], np.float32)}

        def raw_step():
            if not raw.agents:
                raw.reset()
            raw.step(act)

        print(f"raw ParallelEnv step            {_per_call(raw_step, 2000) * 1e3:7.3f} ms")

    env = learner.env
    td = env.rand_action(env.reset())

    def wrapped_step():
        nonlocal td
        out = env.step(td)
        td = env.rand_action(env.step_mdp(out))

    print(f"TorchRL wrapper + transforms    {_per_call(wrapped_step, 1000) * 1e3:7.3f} ms / step")
    td0 = env.reset()
    with torch.no_grad():
        fwd = _per_call(lambda: learner.exploration(td0.clone()), 1000)
    print(f"exploration policy forward      {fwd * 1e3:7.3f} ms")

    collector = Collector(env, learner.exploration, frames_per_batch=int(cfg.trainer.frames_per_batch), total_frames=-1)
    t = time.perf_counter()
    frames = 0
    batches = []
    for batch in collector:
        frames += batch.numel()
        batches.append(batch.select(*learner.keys.replay).reshape(-1))
        if frames >= 2256:
            break
    dt = time.perf_counter() - t
    collector.shutdown()
    print(f"collector (no learning)         {frames / dt:7.0f} frames/s  ({dt / frames * 1e3:.3f} ms / frame)")

    rb = learner.make_replay_buffer(100_000, 64)
    for b in batches:
        rb.extend(b)
    sample = _per_call(rb.sample, 500)
    print(f"replay sample (batch 64)        {sample * 1e3:7.3f} ms")
    b = rb.sample()
    upd = _per_call(lambda: learner.update(b), 300)
    print(f"DDPG update (batch 64)          {upd * 1e3:7.3f} ms  ({1 / upd:.0f} updates/s)")
    loss_fwd = _per_call(lambda: learner.loss(b), 300)
    print(f"  of which DDPGLoss forward     {loss_fwd * 1e3:7.3f} ms")

    ctrl = controller_from_learner(learner)
    t = time.perf_counter()
    for cycle in ("udds", "wltc"):
        simulate(ctrl, cycle, 0.28)
    print(f"evaluation udds + wltc          {time.perf_counter() - t:7.2f} s")
    per_frame = dt / frames
    upf = float(cfg.trainer.updates_per_frame)
    est = per_frame + upf * (upd + sample)
    eps = int(cfg.trainer.episodes)
    print(f"estimate at updates_per_frame={upf:g}: {1 / est:.0f} frames/s; {eps} episodes x 1128 frames "
          f"= {eps * 1128 * est / 60:.1f} min (+ evaluations)")
    env.close()


def full(overrides: list[str]) -> None:
    from phev_marl.train.cli import train_main

    run_dir = tempfile.mkdtemp(prefix="phev_bench_")
    t = time.perf_counter()
    rc = train_main([f"hydra.run.dir={run_dir}", "trainer.compare_baselines=false", *overrides])
    wall = time.perf_counter() - t
    metrics = json.load(open(os.path.join(run_dir, "metrics.json")))
    print(f"== default training: exit {rc}, wall time {wall:.0f} s ({wall / 60:.1f} min), "
          f"training {metrics['computation_time_s']:.0f} s, {metrics['frames']} frames, "
          f"{metrics['frames_per_s']:.0f} frames/s, {metrics['updates']} updates; run dir {run_dir}")
    for cycle, m in metrics["eval"].items():
        s = metrics["eval_start"][cycle]
        print(f"   {cycle}: corrected fuel {s['fuel_corrected_l_per_100km']:.3f} -> {m['fuel_corrected_l_per_100km']:.3f} "
              f"L/100km, end SoC {m['soc_end']:.3f} ({m['soc_error_pct']:.1f} % error)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--full", action="store_true", help="also run the default training")
    parser.add_argument("--systems", default="multi", help="comma-separated: multi,single,joint")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides for --full")
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    for system in args.systems.split(","):
        components(system)
    if args.full:
        full(args.overrides)


if __name__ == "__main__":
    main()
