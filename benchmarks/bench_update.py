"""Cost of one two-agent DDPG update through TorchRL, against the plain-PyTorch floor (a benchmark).

    PYTHONPATH=. python benchmarks/bench_update.py                  # the table below (about 2-3 min)
    PYTHONPATH=. python benchmarks/bench_update.py --ablation       # what each trick of `lean` buys
    PYTHONPATH=. python benchmarks/bench_update.py --compile        # + torch.compile'd DDPGLoss (slow)
    PYTHONPATH=. python benchmarks/bench_update.py --bf16           # + bfloat16 autocast of the loss
    PYTHONPATH=. python benchmarks/bench_update.py --profile lean:1024   # torch.profiler of one variant
    options: --batches 64,1024  --threads 1,2  --rounds 5  --block 0.08  --critic centralised  --obs 4

One *update* is what ``Learner.update`` does plus the replay sample in front of it: sample a batch
from a ``TensorDictReplayBuffer`` (``LazyTensorStorage``, 100 k synthetic transitions in TorchRL's
multi-agent group layout), ``DDPGLoss`` (TD(0) target, target actor and critic), backward of the
summed losses, both Adam steps and the soft target update. Two agents, actor and critic 3 x 64 ReLU
with separate parameters per agent; the critic is independent (IDDPG) unless ``--critic
centralised`` (MADDPG). The losses are built here the way ``phev_marl/train/learners.py`` builds
them, on specs of the env's shapes; the environment itself is not involved.

Variants (``--ablation`` adds ``grouped`` plus one trick at a time):

* ``today``    ``MultiAgentMLP`` (vmap inside ``DDPGLoss``), ``ProbabilisticActor(TanhDelta)``, a
  separate ``torch.cat`` module in front of the critic, default Adam, ``SoftUpdate``, one replay
  sample per update: ``Learner.update`` as written.
* ``grouped``  the same with :class:`phev_marl.train.nets.GroupedMLP` for actor and critic (drop-in).
* ``lean``     ``GroupedMLP``; deterministic actor ``TensorDictModule(net) -> TanhModule`` instead of
  ``ProbabilisticActor(TanhDelta)``; critic ``TensorDictModule(net, in_keys=[obs, action])`` (the net
  concatenates); ``Adam(fused=True)``; ``SoftUpdate`` with one ``torch._foreach_lerp_``; one replay
  sample of ``k * batch`` per ``k`` updates (``--sample-every``, default 8), sliced into views.
* ``compiled`` (``--compile``) ``lean`` with ``torch.compile(loss, dynamic=False)``.
* ``lean+bf16`` (``--bf16``) ``lean`` with the loss forward under ``torch.autocast("cpu",
  torch.bfloat16)`` (AMX matmuls where the CPU has them; changes the numerics: check learning first).
* ``plain``    the floor: the same ``GroupedMLP`` networks and losses in plain PyTorch, tensors
  indexed directly, fused Adam, ``torch._foreach_lerp_``.

Every (batch, threads) cell runs the variants in interleaved rounds, in a shuffled order, each for
``--block`` seconds a round; the table gives the median over rounds (and the best round), sampled
transitions per second at the median, and the speed-up against ``today`` (median over rounds of the
same-round ratio). The machine is shared: the script prints its load and a probe of how many cores
are really free at the start and at the end; compare only numbers from the same run.
"""

from __future__ import annotations

import argparse
import copy
import cProfile
import multiprocessing as mp
import os
import pstats
import random
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import RandomSampler
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhDelta, TanhModule
from torchrl.objectives import DDPGLoss, SoftUpdate, ValueEstimators

from phev_marl.train.nets import ForeachSoftUpdate, GroupedMLP

G = "agents"
OBS, ACT, REW = (G, "observation"), (G, "action"), (G, "reward")
DONE, TERM, VALUE, PARAM, OBS_ACT = (G, "done"), (G, "terminated"), (G, "state_action_value"), (G, "param"), (G, "obs_action")
REPLAY_KEYS = [OBS, ACT, ("next", *OBS), ("next", *REW), ("next", *DONE), ("next", *TERM)]
GAMMA, TAU, ACTOR_LR, CRITIC_LR = 0.99, 0.005, 1e-4, 1e-3


@dataclass(frozen=True)
class Recipe:
    """How one TorchRL variant builds and runs its update."""

    net: str = "grouped"            # multi (MultiAgentMLP) | grouped (GroupedMLP)
    actor: str = "tanh_delta"       # tanh_delta (ProbabilisticActor + TanhDelta) | tanh_module
    cat_module: bool = True         # a separate torch.cat TensorDictModule in front of the critic
    fused_adam: bool = False
    foreach_soft: bool = False      # SoftUpdate.step as one torch._foreach_lerp_
    sample_every: int = 1           # one replay sample of k * batch per k updates
    compile: bool = False           # torch.compile(loss)
    bf16: bool = False              # loss forward under torch.autocast("cpu", torch.bfloat16)


TODAY = Recipe(net="multi")
GROUPED = Recipe()
LEAN = Recipe(actor="tanh_module", cat_module=False, fused_adam=True, foreach_soft=True, sample_every=8)
ABLATION = {
    "grouped+tanh_module": replace(GROUPED, actor="tanh_module"),
    "grouped+no_cat_module": replace(GROUPED, cat_module=False),
    "grouped+fused_adam": replace(GROUPED, fused_adam=True),
    "grouped+foreach_soft": replace(GROUPED, foreach_soft=True),
    "grouped+sample/8": replace(GROUPED, sample_every=8),
}


# ForeachSoftUpdate: one torch._foreach_lerp_ for all targets (the trainer's, phev_marl/train/nets.py).


def synthetic_data(n: int, n_agents: int, obs: int) -> TensorDict:
    """``n`` random transitions in the multi-agent group layout the env produces."""
    return TensorDict({
        OBS: torch.rand(n, n_agents, obs) * 2 - 1,
        ACT: torch.rand(n, n_agents, 1) * 2 - 1,
        ("next", *OBS): torch.rand(n, n_agents, obs) * 2 - 1,
        ("next", *REW): torch.randn(n, n_agents, 1),
        ("next", *DONE): torch.rand(n, n_agents, 1) < 0.001,
        ("next", *TERM): torch.zeros(n, n_agents, 1, dtype=torch.bool),
    }, batch_size=[n])


def _nets(net: str, n_agents: int, obs: int, centralised: bool) -> tuple[nn.Module, nn.Module]:
    cls: Any = MultiAgentMLP if net == "multi" else GroupedMLP
    actor = cls(n_agent_inputs=obs, n_agent_outputs=1, n_agents=n_agents, centralized=False, share_params=False,
                depth=3, num_cells=64, activation_class=nn.ReLU)
    critic = cls(n_agent_inputs=obs + 1, n_agent_outputs=1, n_agents=n_agents, centralized=centralised,
                 share_params=False, depth=3, num_cells=64, activation_class=nn.ReLU)
    return actor, critic


class TorchRLRunner:
    """One variant's actor, critic, DDPGLoss, SoftUpdate, Adams, sampling from a shared buffer."""

    def __init__(self, recipe: Recipe, buffer: TensorDictReplayBuffer, n_agents: int, obs: int,
                 centralised: bool) -> None:
        self.recipe = recipe
        self.buffer = buffer
        spec = Bounded(-1.0, 1.0, shape=(n_agents, 1))
        actor_net, critic_net = _nets(recipe.net, n_agents, obs, centralised)
        if recipe.actor == "tanh_delta":  # as learners.py builds it
            self.policy: nn.Module = ProbabilisticActor(
                module=TensorDictModule(actor_net, in_keys=[OBS], out_keys=[PARAM]), spec=spec, in_keys=[PARAM],
                out_keys=[ACT], distribution_class=TanhDelta,
                distribution_kwargs={"low": spec.space.low, "high": spec.space.high}, return_log_prob=False)
        else:
            self.policy = TensorDictSequential(TensorDictModule(actor_net, in_keys=[OBS], out_keys=[PARAM]),
                                               TanhModule(in_keys=[PARAM], out_keys=[ACT], spec=spec))
        if recipe.cat_module:  # as learners.py builds it
            critic: nn.Module = TensorDictSequential(
                TensorDictModule(lambda o, u: torch.cat([o, u], dim=-1), in_keys=[OBS, ACT], out_keys=[OBS_ACT]),
                TensorDictModule(critic_net, in_keys=[OBS_ACT], out_keys=[VALUE]))
        else:  # both nets concatenate their inputs themselves
            critic = TensorDictModule(critic_net, in_keys=[OBS, ACT], out_keys=[VALUE])
        self.loss = DDPGLoss(actor_network=self.policy, value_network=critic, delay_actor=True, delay_value=True,
                             loss_function="l2")
        self.loss.set_keys(state_action_value=VALUE, reward=REW, done=DONE, terminated=TERM)
        self.loss.make_value_estimator(ValueEstimators.TD0, gamma=GAMMA)
        self.updater = (ForeachSoftUpdate if recipe.foreach_soft else SoftUpdate)(self.loss, tau=TAU)
        kw: dict[str, Any] = {"fused": True} if recipe.fused_adam else {}
        self.actor_optim = torch.optim.Adam(list(self.loss.actor_network_params.flatten_keys().values()),
                                            lr=ACTOR_LR, **kw)
        self.critic_optim = torch.optim.Adam(list(self.loss.value_network_params.flatten_keys().values()),
                                             lr=CRITIC_LR, **kw)
        self.loss_fn: Callable[[TensorDict], TensorDict] = (torch.compile(self.loss, dynamic=False) if recipe.compile
                                                            else self.loss)
        self._queue: list[TensorDict] = []
        self._queue_batch = 0

    def sample(self, batch: int) -> TensorDict:
        """One batch: a fresh replay sample, or the next slice of a ``k * batch`` sample."""
        k = self.recipe.sample_every
        if k == 1:
            return self.buffer.sample(batch)
        if not self._queue or self._queue_batch != batch:
            big = self.buffer.sample(batch * k)
            self._queue = [big[i * batch:(i + 1) * batch] for i in range(k - 1, -1, -1)]
            self._queue_batch = batch
        return self._queue.pop()

    def losses(self, batch: TensorDict) -> TensorDict:
        """The DDPGLoss output (under bfloat16 autocast for the ``bf16`` recipe)."""
        if self.recipe.bf16:
            with torch.autocast("cpu", dtype=torch.bfloat16):
                return self.loss_fn(batch)
        return self.loss_fn(batch)

    def update(self, batch: TensorDict) -> tuple[float, float]:
        """``Learner.update``: backward on the summed losses, both Adam steps, the soft update."""
        losses = self.losses(batch)
        total = losses["loss_actor"] + losses["loss_value"]
        self.actor_optim.zero_grad(set_to_none=True)
        self.critic_optim.zero_grad(set_to_none=True)
        total.backward()
        self.actor_optim.step()
        self.critic_optim.step()
        self.updater.step()
        return float(losses["loss_actor"].detach()), float(losses["loss_value"].detach())

    def step(self, batch: int) -> None:
        """Sample + update."""
        self.update(self.sample(batch))

    def timed_step(self, batch: int) -> dict[str, float]:
        """One step, timed by phase (seconds)."""
        t0 = time.perf_counter()
        b = self.sample(batch)
        t1 = time.perf_counter()
        losses = self.losses(b)
        total = losses["loss_actor"] + losses["loss_value"]
        t2 = time.perf_counter()
        self.actor_optim.zero_grad(set_to_none=True)
        self.critic_optim.zero_grad(set_to_none=True)
        total.backward()
        t3 = time.perf_counter()
        self.actor_optim.step()
        self.critic_optim.step()
        t4 = time.perf_counter()
        self.updater.step()
        t5 = time.perf_counter()
        float(losses["loss_actor"].detach()), float(losses["loss_value"].detach())
        return {"sample": t1 - t0, "loss fwd": t2 - t1, "backward": t3 - t2, "adam": t4 - t3, "soft upd": t5 - t4,
                "other": time.perf_counter() - t5}

    def act(self, td: TensorDict) -> TensorDict:
        """The deterministic policy forward the collector runs."""
        return self.policy(td)


class PlainRunner:
    """The floor: the same networks and DDPG losses in plain PyTorch, no TensorDict on the way."""

    def __init__(self, data: TensorDict, n_agents: int, obs: int, centralised: bool) -> None:
        self.actor, self.critic = _nets("grouped", n_agents, obs, centralised)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.critic_detached = copy.deepcopy(self.critic)  # shares the critic's storage, no grad
        for name, p in self.critic.named_parameters():
            setattr(self.critic_detached, name, nn.Parameter(p.data, requires_grad=False))
        self.actor_optim = torch.optim.Adam(self.actor.parameters(), lr=ACTOR_LR, fused=True)
        self.critic_optim = torch.optim.Adam(self.critic.parameters(), lr=CRITIC_LR, fused=True)
        self.sources = [p.data for p in [*self.actor.parameters(), *self.critic.parameters()]]
        self.targets = [p.data for p in [*self.actor_target.parameters(), *self.critic_target.parameters()]]
        self.store = [data.get(k).contiguous() for k in (OBS, ACT, ("next", *OBS), ("next", *REW), ("next", *TERM))]
        self.size = data.shape[0]

    def sample(self, batch: int) -> list[torch.Tensor]:
        """Uniform indices with replacement (as ``RandomSampler``), one gather per tensor."""
        idx = torch.randint(self.size, (batch,))
        return [t[idx] for t in self.store]

    def losses(self, b: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """DDPG actor and critic losses (TD(0) target from the target networks)."""
        obs, act, next_obs, reward, terminated = b
        with torch.no_grad():
            next_q = self.critic_target(next_obs, torch.tanh(self.actor_target(next_obs)))
            target = reward + GAMMA * (~terminated) * next_q
        loss_value = (self.critic(obs, act) - target).pow(2).mean()
        loss_actor = -self.critic_detached(obs, torch.tanh(self.actor(obs))).mean()
        return loss_actor, loss_value

    def step(self, batch: int) -> None:
        """Sample + update."""
        self.timed_step(batch)

    def timed_step(self, batch: int) -> dict[str, float]:
        """One step, timed by phase (seconds)."""
        t0 = time.perf_counter()
        b = self.sample(batch)
        t1 = time.perf_counter()
        loss_actor, loss_value = self.losses(b)
        t2 = time.perf_counter()
        self.actor_optim.zero_grad(set_to_none=True)
        self.critic_optim.zero_grad(set_to_none=True)
        (loss_actor + loss_value).backward()
        t3 = time.perf_counter()
        self.actor_optim.step()
        self.critic_optim.step()
        t4 = time.perf_counter()
        torch._foreach_lerp_(self.targets, self.sources, TAU)
        t5 = time.perf_counter()
        float(loss_actor.detach()), float(loss_value.detach())
        return {"sample": t1 - t0, "loss fwd": t2 - t1, "backward": t3 - t2, "adam": t4 - t3, "soft upd": t5 - t4,
                "other": time.perf_counter() - t5}

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic policy forward (tanh of the actor's output)."""
        return torch.tanh(self.actor(obs))


def _spin(n: int) -> float:
    t = time.perf_counter()
    x = 0
    for i in range(n):
        x += i
    return time.perf_counter() - t


def free_cores(n: int = 1_500_000) -> tuple[float, float]:
    """A busy loop alone (ms, best of 3) and roughly how many cores are free (two loops side by side)."""
    alone = min(_spin(n) for _ in range(3))
    ctx = mp.get_context("fork")
    with ctx.Pool(2) as pool:
        together = min(max(pool.map(_spin, [n, n])) for _ in range(3))
    return alone * 1e3, min(2.0, 2.0 * alone / together)


def machine_line() -> str:
    """CPUs, load average, the speed of one core (a reference loop) and the free-core probe."""
    loop_ms, free = free_cores()
    return (f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} / {os.getloadavg()[1]:.2f} (1 / 5 min), "
            f"reference loop {loop_ms:.0f} ms, free-core probe {free:.2f} of 2")


def measure(runners: dict[str, Any], batch: int, rounds: int, block_s: float, warmup: int = 2) -> dict[str, list[float]]:
    """Seconds per update of each runner, one entry per round; rounds interleave the runners.

    A round runs each runner (in a shuffled order) for at least ``block_s`` seconds and one update.
    """
    for r in runners.values():
        for _ in range(warmup):
            r.step(batch)
    out: dict[str, list[float]] = {name: [] for name in runners}
    names = list(runners)
    for _ in range(rounds):
        random.shuffle(names)
        for name in names:
            step = runners[name].step
            n, t0 = 0, time.perf_counter()
            while True:
                step(batch)
                n += 1
                el = time.perf_counter() - t0
                if el >= block_s:
                    break
            out[name].append(el / n)
    return out


def print_table(rows: list[tuple[str, int, int, list[float], list[float] | None]]) -> None:
    """variant, batch, threads, median and best ms, transitions/s, speed-up against today."""
    print(f"{'variant':<22}{'batch':>6}{'thr':>4}{'median ms':>11}{'best ms':>9}{'transitions/s':>15}{'x today':>9}")
    for name, batch, threads, ts, ref in rows:
        med = statistics.median(ts)
        speed = f"{statistics.median(a / b for a, b in zip(ref, ts)):.2f}" if ref is not None else "-"
        print(f"{name:<22}{batch:>6}{threads:>4}{med * 1e3:>11.3f}{min(ts) * 1e3:>9.3f}{batch / med:>15,.0f}{speed:>9}")


def actor_forward(runners: dict[str, Any], n_agents: int, obs: int, threads: list[int], block_s: float = 0.03) -> None:
    """Deterministic actor forward, both agents, for one env (td batch []) and for 1024 envs."""
    print("\n== actor forward (no grad; collection): median over 5 blocks, microseconds per call")
    print(f"{'variant':<22}{'thr':>4}{'N=1 us':>10}{'N=1024 us':>11}")
    for th in threads:
        torch.set_num_threads(th)
        for name, r in runners.items():
            res = []
            for n in (1, 1024):
                shape = () if n == 1 else (n,)
                x = torch.rand(*shape, n_agents, obs) * 2 - 1
                td = TensorDict({OBS: x}, batch_size=shape)
                arg: Any = x if isinstance(r, PlainRunner) else td
                blocks = []
                with torch.no_grad():
                    for _ in range(3):
                        r.act(arg)
                    for _ in range(5):
                        k, t = 0, time.perf_counter()
                        while time.perf_counter() - t < block_s:
                            r.act(arg)
                            k += 1
                        blocks.append((time.perf_counter() - t) / k)
                res.append(statistics.median(blocks) * 1e6)
            print(f"{name:<22}{th:>4}{res[0]:>10.1f}{res[1]:>11.1f}")


def breakdown(runners: dict[str, Any], batch: int, threads: int, blocks: int = 6, per_block: int = 8) -> None:
    """Time of each phase of an update, per runner: median over blocks of the block means.

    Block means (of ``per_block`` updates, a multiple of ``lean``'s ``sample_every`` by default)
    keep the one-sample-per-k-updates cost amortised; the median over blocks drops noise bursts.
    """
    torch.set_num_threads(threads)
    print(f"\n== where the time goes: batch {batch}, {threads} thread(s), ms per update by phase "
          f"(median over {blocks} blocks of {per_block} updates)")
    phases = ["sample", "loss fwd", "backward", "adam", "soft upd", "other"]
    print(f"{'variant':<22}" + "".join(f"{p:>10}" for p in phases) + f"{'sum':>9}")
    for name, r in runners.items():
        for _ in range(per_block):
            r.timed_step(batch)
        means = []
        for _ in range(blocks):
            per = [r.timed_step(batch) for _ in range(per_block)]
            means.append({k: sum(p[k] for p in per) / per_block for k in phases})
        meds = [statistics.median(m[k] for m in means) * 1e3 for k in phases]
        print(f"{name:<22}" + "".join(f"{m:>10.3f}" for m in meds) + f"{sum(meds):>9.3f}")


def profile(runner: Any, batch: int, threads: int, n: int = 30) -> None:
    """torch.profiler (self CPU time by op) and cProfile (cumulative, Python) of ``n`` updates."""
    from torch.profiler import profile as torch_profile

    torch.set_num_threads(threads)
    for _ in range(5):
        runner.step(batch)
    with torch_profile() as prof:
        for _ in range(n):
            runner.step(batch)
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=20))
    pr = cProfile.Profile()
    pr.enable()
    for _ in range(n):
        runner.step(batch)
    pr.disable()
    pstats.Stats(pr).sort_stats("cumulative").print_stats(30)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batches", default="64,256,1024,2048,4096,8192")
    parser.add_argument("--threads", default="1,2")
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--block", type=float, default=0.08, help="seconds per variant per round")
    parser.add_argument("--critic", default="independent", choices=["independent", "centralised"])
    parser.add_argument("--obs", type=int, default=2, help="observation features per agent")
    parser.add_argument("--agents", type=int, default=2)
    parser.add_argument("--sample-every", type=int, default=8, help="lean: one replay sample per k updates")
    parser.add_argument("--ablation", action="store_true", help="add grouped + one trick of lean at a time")
    parser.add_argument("--compile", action="store_true", help="add lean with torch.compile(loss)")
    parser.add_argument("--bf16", action="store_true", help="add lean with a bfloat16-autocast loss forward")
    parser.add_argument("--variants", default="today,grouped,lean,plain")
    parser.add_argument("--profile", default=None, help="VARIANT:BATCH[:THREADS]: profile one variant and exit")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    torch.manual_seed(args.seed)
    random.seed(args.seed)
    import torchrl

    centralised = args.critic == "centralised"
    print(f"torch {torch.__version__}, torchrl {torchrl.__version__}; {args.agents} agents, obs {args.obs}, "
          f"critic {args.critic}, 3 x 64 ReLU actor and critic per agent")
    print(f"machine at start: {machine_line()}")
    data = synthetic_data(100_000, args.agents, args.obs)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100_000), sampler=RandomSampler())
    buffer.extend(data)

    recipes: dict[str, Recipe] = {"today": TODAY, "grouped": GROUPED,
                                  "lean": replace(LEAN, sample_every=args.sample_every)}
    if args.ablation:
        recipes.update(ABLATION)
    if args.compile:
        recipes["compiled"] = replace(LEAN, sample_every=args.sample_every, compile=True)
    if args.bf16:
        recipes["lean+bf16"] = replace(LEAN, sample_every=args.sample_every, bf16=True)
    wanted = (args.variants.split(",") + (list(ABLATION) if args.ablation else [])
              + (["compiled"] if args.compile else []) + (["lean+bf16"] if args.bf16 else []))

    def make(name: str) -> Any:
        if name == "plain":
            return PlainRunner(data, args.agents, args.obs, centralised)
        return TorchRLRunner(recipes[name], buffer, args.agents, args.obs, centralised)

    if args.profile:
        name, batch, *rest = args.profile.split(":")
        profile(make(name), int(batch), int(rest[0]) if rest else 1)
        return

    runners = {name: make(name) for name in wanted}
    batches = [int(b) for b in args.batches.split(",")]
    threads = [int(t) for t in args.threads.split(",")]
    if "compiled" in runners:  # static shapes: one compilation per batch size (and per thread count)
        torch.set_num_threads(threads[0])
        t = time.perf_counter()
        runners["compiled"].step(batches[0])
        print(f"torch.compile: first call (compilation, batch {batches[0]}) {time.perf_counter() - t:.1f} s; "
              f"each new batch size or thread count compiles again")
    t_start = time.perf_counter()
    rows = []
    for i, th in enumerate(threads):
        if i:
            print(f"machine before the {th}-thread rows: {machine_line()}")
        torch.set_num_threads(th)
        for batch in batches:
            res = measure(runners, batch, args.rounds, args.block)
            ref = res.get("today")
            for name in runners:
                rows.append((name, batch, th, res[name], None if name == "today" else ref))
    print(f"\n== one update (replay sample + DDPGLoss + backward + 2 Adam steps + soft update), "
          f"{args.rounds} interleaved rounds of {args.block:g} s per variant")
    print_table(rows)
    best = max((r for r in rows if r[0] != "plain"), key=lambda r: r[1] / statistics.median(r[3]))
    print(f"best TorchRL path: {best[0]} at batch {best[1]}, {best[2]} thread(s): "
          f"{best[1] / statistics.median(best[3]):,.0f} sampled transitions/s (target 150,000)")
    print(f"(table took {time.perf_counter() - t_start:.0f} s)")

    breakdown(runners, 1024 if 1024 in batches else batches[-1], threads[0])
    actor_forward({k: v for k, v in runners.items() if k in ("today", "grouped", "lean", "plain")}, args.agents,
                  args.obs, threads)
    print(f"\nmachine at end: {machine_line()}")


if __name__ == "__main__":
    main()
