"""Training throughput: collection, the update, and the default training's wall time (a benchmark, not a test).

    PYTHONPATH=. python benchmarks/bench_train.py                  # collection + update (about 2 minutes)
    PYTHONPATH=. python benchmarks/bench_train.py --full           # + the README's main job, `phev-marl train`
    PYTHONPATH=. python benchmarks/bench_train.py --full --baseline  # + the one-vehicle reference path (preset=pettingzoo)

Prints, each beside the old path measured in the same run (medians over ``--repeats``):

* **collection** with the exploration policy (actor + OU noise, no learning) through TorchRL's
  ``Collector``: the reference path (one vehicle through ``PettingZooWrapper``) and the batched env
  at ``num_envs`` 64, 256 and 1024 (target: 300 k frames/s at 1024);
* **the whole two-agent update** (replay draw + ``DDPGLoss`` + backward + both Adam steps + soft
  target update, as ``Trainer._do_updates`` runs it) at batch 64 (the old default) and 1024-4096,
  in sampled transitions per second (target: 150 k/s); ``benchmarks/bench_update.py`` breaks it down;
* with ``--full``: the default training's wall time, frames, updates and final evaluation (target:
  120 s), and with ``--baseline`` the one-vehicle reference path (preset=pettingzoo) run the same way.

Numbers depend on the machine's load: run it on an idle machine and report the machine and the load
average it prints.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time

import torch


def _cfg(**over):
    from omegaconf import OmegaConf

    from phev_marl.train.config import default_config

    cfg = default_config()
    for key, value in over.items():
        OmegaConf.update(cfg, key, value, merge=False)
    return cfg


def collection(repeats: int) -> None:
    from torchrl.collectors import Collector

    from phev_marl.train.learners import build_learner
    from phev_marl import set_threads

    print("== collection: exploration policy (actor + OU), no learning; frames/s (median of repeats)")
    rows = [("pettingzoo (PettingZooWrapper, 1 vehicle)", dict(**{"env.backend": "pettingzoo", "env.num_envs": 1}),
             24, 48)]
    for n in (64, 256, 1024):
        rows.append((f"batched, num_envs={n}", {"env.num_envs": n}, 24 * n, 4))
    results = {}
    for name, over, fpb, batches in rows:
        set_threads(1)
        torch.manual_seed(0)
        learner = build_learner(_cfg(**over))
        collector = Collector(learner.env, learner.exploration, frames_per_batch=fpb, total_frames=-1)
        set_threads(1)
        it = iter(collector)
        next(it)
        rates = []
        for _ in range(repeats):
            t = time.perf_counter()
            frames = sum(next(it).numel() for _ in range(batches))
            rates.append(frames / (time.perf_counter() - t))
        collector.shutdown()
        results[name] = statistics.median(rates)
        print(f"  {name:<42} {results[name]:>10.0f} frames/s")
    base = results[rows[0][0]]
    for name in list(results)[1:]:
        print(f"  {name:<42} {results[name] / base:>9.0f}x the pettingzoo path")


def updates(repeats: int) -> None:
    from phev_marl.train.learners import build_learner
    from phev_marl import set_threads

    print("== the whole two-agent update (replay draw + loss + backward + Adam + soft update), 1 thread")
    set_threads(1)
    torch.manual_seed(0)
    learner = build_learner(_cfg(**{"env.num_envs": 256}))
    data = learner.env.rollout(200, learner.exploration, break_when_any_done=False).reshape(-1)
    rb = learner.make_replay_buffer(100_000)
    rb.extend(data.select(*learner.keys.replay))
    base = None
    for batch in (64, 1024, 2048, 4096):
        k = 8  # updates per round, one replay draw per round (as the trainer)
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            big = rb.sample(k * batch)
            for i in range(k):
                learner.update(big[i * batch:(i + 1) * batch])
            times.append((time.perf_counter() - t) / k)
        ms = statistics.median(times)
        rate = batch / ms
        base = base or rate
        print(f"  batch {batch:>5}: {ms * 1e3:7.2f} ms / update, {rate / 1e3:7.1f} k transitions/s "
              f"({rate / base:4.1f}x batch 64)")


def full(overrides: list[str], label: str) -> None:
    from phev_marl.train.cli import train_main

    run_dir = tempfile.mkdtemp(prefix="phev_bench_")
    t = time.perf_counter()
    rc = train_main([f"hydra.run.dir={run_dir}", "trainer.progress=false", *overrides])
    wall = time.perf_counter() - t
    metrics = json.load(open(os.path.join(run_dir, "metrics.json")))
    print(f"== {label}: exit {rc}, wall time {wall:.0f} s ({wall / 60:.1f} min) incl. start-up and the baseline "
          f"table, training {metrics['computation_time_s']:.0f} s (updates {metrics['time_update_s']:.0f} s, "
          f"validation/evaluation {metrics['time_eval_s']:.0f} s), {metrics['frames']} frames, "
          f"{metrics['updates']} updates, kept episode {metrics['best_episode']}; run dir {run_dir}")
    for cycle, m in metrics["eval"].items():
        print(f"   {cycle}: corrected fuel {m['fuel_corrected_l_per_100km']:.3f} L/100km, end SoC {m['soc_end']:.3f} "
              f"({m['soc_error_pct']:.1f} % error)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--full", action="store_true", help="also run the default training (the README's main job)")
    parser.add_argument("--baseline", action="store_true", help="with --full: also the one-vehicle reference path "
                        "(preset=pettingzoo, about 10 min)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("overrides", nargs="*", help="Hydra overrides for --full")
    args = parser.parse_args()
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}, torch {torch.__version__}")
    collection(args.repeats)
    updates(args.repeats)
    if args.full:
        full(args.overrides, "default training (phev-marl train)")
        if args.baseline:
            full(["preset=pettingzoo", *args.overrides], "reference path (preset=pettingzoo)")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
