"""Benchmark (prints figures, asserts nothing): decision latency and throughput of an exported policy.

    PYTHONPATH=. python benchmarks/bench_policy.py [--run-dir outputs/<run>] [--rounds 15]

For each export format (numpy, onnx through onnxruntime, torchscript) and, as the baseline in the same
run, torch's own forward (the single ``DeployedActor`` module that the torchscript and onnx files
hold), and the evaluation controller ``PolicyController.actions`` (numpy: the exported
numpy policy's ``NumpyActor``), it prints the medians over interleaved rounds of

* the latency of one decision of both agents at N = 1 (observation ``(1, F)`` float32 -> the two
  actions), in microseconds: wall time per call (median of the rounds' means, and the fastest round)
  and this thread's CPU time per call (what the decision costs when no other job holds the core);
* decisions per second at N = 1024 (one call for 1024 vehicles);
* for the numpy policy, the evaluation controller and the same controller deciding with torch's
  ``DeployedActor``, the whole controller step on a UDDS drive
  (building the observation, the decision, the simulator's commands), median per step.

Everything runs on one thread (``OPENBLAS_NUM_THREADS=1`` etc. are set before numpy is imported,
torch and onnxruntime get one thread). Without ``--run-dir`` the policy is an untrained actor of the
default config (3 x 64 ReLU per agent, observation [t_dem, soc, speed, accel]); the latency of these
dense layers does not depend on the weights' values, but a trained checkpoint may hold denormal
floats, which slow some CPU kernels (``--run-dir`` measures a real one). The target is
<= 20 us per decision (both agents) at N = 1 for the numpy path. The machine is shared: the load
average is printed before and after; compare figures of one run only.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import copy  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402
from _timing import TimedController  # noqa: E402  (benchmarks/_timing.py; the script's folder is on sys.path)


def _mean_us(fn, x, calls: int) -> tuple[float, float]:
    """Mean wall time and mean CPU time of this thread per call, us."""
    c0, t0 = time.thread_time(), time.perf_counter()
    for _ in range(calls):
        fn(x)
    t1, c1 = time.perf_counter(), time.thread_time()
    return (t1 - t0) / calls * 1e6, (c1 - c0) / calls * 1e6



def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run-dir", default=None, help="a trained run to export (default: an untrained default actor)")
    parser.add_argument("--rounds", type=int, default=15, help="interleaved rounds; the median is printed")
    parser.add_argument("--calls", type=int, default=2000, help="calls per round at N = 1")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)

    from phev_marl.control import ExportedPolicy
    from phev_marl.control.exported import EXPORT_FORMATS, EXPORT_SUFFIXES
    from phev_marl.sim import load_vehicle, simulate
    from phev_marl.train.config import default_config, validate
    from phev_marl.train.export import DeployedActor, export_controller
    from phev_marl.train.learners import build_learner
    from phev_marl.train.policy import controller_from_learner, load_controller

    load0 = os.getloadavg()
    if args.run_dir:
        ctrl = load_controller(args.run_dir)
        source = args.run_dir
    else:
        cfg = default_config(["env.num_envs=1"])
        validate(cfg)
        learner = build_learner(cfg, seed=0)
        learner.env.close()
        ctrl = controller_from_learner(learner)
        source = "untrained default actor"
    vehicle = load_vehicle()
    tmp = Path(tempfile.mkdtemp(prefix="bench_policy_"))
    policies: dict[str, ExportedPolicy] = {}
    for fmt in EXPORT_FORMATS:
        try:
            path = export_controller(ctrl, fmt, tmp / f"policy{EXPORT_SUFFIXES[fmt]}", vehicle, "immd_phev")
            policies[fmt] = ExportedPolicy.load(path)
        except ImportError as exc:
            print(f"{fmt}: skipped ({exc})")
    module = DeployedActor(ctrl).eval()

    def torch_module(x: np.ndarray) -> torch.Tensor:
        with torch.no_grad():
            return module(torch.from_numpy(x))

    f = next(iter(policies.values())).n_features
    rng = np.random.default_rng(0)
    x1 = rng.uniform(-1, 1, (1, f)).astype(np.float32)
    xb = rng.uniform(-1, 1, (1024, f)).astype(np.float32)
    candidates = {f"{fmt} (ExportedPolicy.act)": p.act for fmt, p in policies.items()}
    candidates["PolicyController.actions (evaluation, numpy)"] = ctrl.actions
    candidates["torch: DeployedActor forward"] = torch_module
    for fn in candidates.values():  # warm-up
        for _ in range(200):
            fn(x1)
        fn(xb)
    lat: dict[str, list[float]] = {k: [] for k in candidates}
    cpu: dict[str, list[float]] = {k: [] for k in candidates}
    thr: dict[str, list[float]] = {k: [] for k in candidates}
    for _ in range(args.rounds):
        for name, fn in candidates.items():
            wall, busy = _mean_us(fn, x1, args.calls)
            lat[name].append(wall)
            cpu[name].append(busy)
            thr[name].append(1024 / (_mean_us(fn, xb, 20)[0] * 1e-6))
    step: dict[str, float] = {}
    torch_ctrl = copy.copy(ctrl)  # the evaluation controller, deciding with torch's forward
    torch_ctrl.actions = lambda x: torch_ctrl._fixed_rules(torch_module(x).double().numpy())
    for name, c in (("numpy (ExportedPolicy)", policies["numpy"]), ("PolicyController (numpy)", ctrl),
                    ("PolicyController deciding with torch", torch_ctrl)):
        timed = TimedController(c)
        samples = []
        for _ in range(3):
            simulate(timed, "udds", 0.28)
            samples.extend(timed.times)
        step[name] = float(np.median(samples) * 1e6)
    load1 = os.getloadavg()

    print(f"policy: {source}; system {ctrl.system}, observation {list(ctrl.observation)} ({f} features)")
    print(f"load average before {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, after {load1[0]:.2f} {load1[1]:.2f} "
          f"{load1[2]:.2f} (2-core machine shared with other jobs); one thread; medians of {args.rounds} rounds")
    print(f"{'implementation':<46} {'N=1 latency [us]':>17} {'(fastest round)':>15} {'CPU time [us]':>13} "
          f"{'N=1024 decisions/s':>19}")
    for name in candidates:
        print(f"{name:<46} {np.median(lat[name]):>17.1f} {min(lat[name]):>15.1f} {np.median(cpu[name]):>13.1f} "
              f"{np.median(thr[name]):>19,.0f}")
    print("(latency: wall time per call, median of the rounds' means; CPU time: this thread's CPU time per call,"
          " which leaves out the time other jobs held the core)")
    print("whole controller step on UDDS (observation + decision + commands), median per step:")
    for name, us in step.items():
        print(f"  {name:<44} {us:>17.1f} us")
    target = np.median(lat["numpy (ExportedPolicy.act)"])
    print(f"target <= 20 us per decision (both agents) at N = 1, numpy: {target:.1f} us "
          f"({'met' if target <= 20 else 'not met'} in this run)")


if __name__ == "__main__":
    main()
