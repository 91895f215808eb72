"""GroupedMLP: per-agent equivalence, MultiAgentMLP parity, DDPGLoss and TD3Loss compatibility."""

from __future__ import annotations

import copy

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhDelta, TanhModule
from torchrl.objectives import DDPGLoss, SoftUpdate, TD3Loss, ValueEstimators

from phev_marl.train.nets import GroupedMLP

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

G = "agents"
N_AGENTS = 2
OBS = 3


def _agent_mlp(fan_in: int, fan_out: int, cells: list[int], act: type[nn.Module]) -> nn.Sequential:
    sizes = [fan_in, *cells, fan_out]
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(act())
    return nn.Sequential(*layers)


@pytest.mark.parametrize("centralized", [False, True])
@pytest.mark.parametrize("act", [nn.ReLU, nn.Tanh, nn.ELU, nn.LeakyReLU, nn.SiLU])
def test_equals_per_agent_sequentials(centralized: bool, act: type[nn.Module]) -> None:
    torch.manual_seed(0)
    cells = [16, 8, 5]
    net = GroupedMLP(OBS, 2, N_AGENTS, centralized=centralized, share_params=False, num_cells=cells,
                     activation_class=act)
    fan_in = OBS * N_AGENTS if centralized else OBS
    seqs = [_agent_mlp(fan_in, 2, cells, act) for _ in range(N_AGENTS)]
    net.load_agent_mlps(seqs)
    x = torch.randn(4, 7, N_AGENTS, OBS, requires_grad=True)
    out = net(x)
    assert out.shape == (4, 7, N_AGENTS, 2)
    for i, seq in enumerate(seqs):
        inp = x.flatten(-2) if centralized else x[..., i, :]
        torch.testing.assert_close(out[..., i, :], seq(inp))
    # gradients flow to the input and every parameter, and match the per-agent modules'
    out.square().sum().backward()
    ref_x = x.detach().clone().requires_grad_(True)
    sum(seq(ref_x.flatten(-2) if centralized else ref_x[..., i, :]).square().sum() for i, seq in enumerate(seqs)).backward()
    torch.testing.assert_close(x.grad, ref_x.grad)
    for i, seq in enumerate(seqs):
        linears = [m for m in seq if isinstance(m, nn.Linear)]
        for k, lin in enumerate(linears):
            torch.testing.assert_close(net.weight(k).grad[i], lin.weight.grad.T)
            torch.testing.assert_close(net.bias(k).grad[i, 0], lin.bias.grad)
    # agent_mlps() gives detached plain copies that compute the same thing
    for i, seq in enumerate(net.agent_mlps()):
        inp = x.detach().flatten(-2) if centralized else x.detach()[..., i, :]
        torch.testing.assert_close(seq(inp), out.detach()[..., i, :])


@pytest.mark.parametrize("centralized", [False, True])
@pytest.mark.parametrize("share_params", [False, True])
def test_matches_multi_agent_mlp(centralized: bool, share_params: bool) -> None:
    torch.manual_seed(1)
    kw = dict(centralized=centralized, share_params=share_params, depth=3, num_cells=32, activation_class=nn.ReLU)
    ref = MultiAgentMLP(n_agent_inputs=OBS, n_agent_outputs=2, n_agents=N_AGENTS, **kw)
    net = GroupedMLP(n_agent_inputs=OBS, n_agent_outputs=2, n_agents=N_AGENTS, **kw)
    net.load_multi_agent_mlp(ref)
    for shape in [(), (5,), (2, 3)]:
        x = torch.randn(*shape, N_AGENTS, OBS)
        out = net(x)
        assert out.shape == (*shape, N_AGENTS, 2)
        torch.testing.assert_close(out, ref(x))
    # several inputs are concatenated on the last dimension, as MultiAgentMLP does
    a, b = torch.randn(6, N_AGENTS, 1), torch.randn(6, N_AGENTS, OBS - 1)
    torch.testing.assert_close(net(a, b), ref(a, b))


def test_constructor_defaults_and_errors() -> None:
    assert GroupedMLP(OBS, 1, N_AGENTS, centralized=False).layer_sizes == [(OBS, 1)]
    assert GroupedMLP(OBS, 1, N_AGENTS, centralized=True, depth=2).layer_sizes == [(OBS * N_AGENTS, 32), (32, 32), (32, 1)]
    assert GroupedMLP(OBS, 1, N_AGENTS, centralized=False, num_cells=[4, 5]).layer_sizes == [(OBS, 4), (4, 5), (5, 1)]
    with pytest.raises(ValueError):
        GroupedMLP(OBS, 1, N_AGENTS, centralized=False, depth=3, num_cells=[4, 5])
    with pytest.raises(ValueError):
        GroupedMLP(OBS, 1, N_AGENTS, centralized=False, num_cells=8)
    net = GroupedMLP(OBS, 1, N_AGENTS, centralized=False, depth=1, num_cells=4)
    with pytest.raises(ValueError):
        net(torch.zeros(5, N_AGENTS + 1, OBS))
    with pytest.raises(ValueError):
        net(torch.zeros(5, N_AGENTS, OBS + 1))
    # parameters: [n_agents, in, out] weights and [n_agents, 1, out] biases, nn.Linear-like init bounds
    assert net.weight(0).shape == (N_AGENTS, OBS, 4) and net.bias(1).shape == (N_AGENTS, 1, 1)
    assert net.weight(0).abs().max() <= OBS ** -0.5
    # state_dict round trip and deepcopy
    other = GroupedMLP(OBS, 1, N_AGENTS, centralized=False, depth=1, num_cells=4)
    other.load_state_dict(net.state_dict())
    x = torch.randn(3, N_AGENTS, OBS)
    torch.testing.assert_close(other(x), net(x))
    torch.testing.assert_close(copy.deepcopy(net)(x), net(x))


def _specs_and_data(batch: int) -> tuple[Bounded, TensorDict]:
    spec = Bounded(-1.0, 1.0, shape=(N_AGENTS, 1))
    td = TensorDict({
        (G, "observation"): torch.randn(batch, N_AGENTS, OBS),
        (G, "action"): torch.rand(batch, N_AGENTS, 1) * 2 - 1,
        ("next", G, "observation"): torch.randn(batch, N_AGENTS, OBS),
        ("next", G, "reward"): torch.randn(batch, N_AGENTS, 1),
        ("next", G, "done"): torch.zeros(batch, N_AGENTS, 1, dtype=torch.bool),
        ("next", G, "terminated"): torch.zeros(batch, N_AGENTS, 1, dtype=torch.bool),
    }, batch_size=[batch])
    return spec, td


def _actor_critic(centralized: bool, tanh_delta: bool, spec: Bounded) -> tuple[nn.Module, nn.Module]:
    actor_net = GroupedMLP(OBS, 1, N_AGENTS, centralized=False, share_params=False, depth=2, num_cells=16,
                           activation_class=nn.ReLU)
    critic_net = GroupedMLP(OBS + 1, 1, N_AGENTS, centralized=centralized, share_params=False, depth=2,
                            num_cells=16, activation_class=nn.ReLU)
    net_module = TensorDictModule(actor_net, in_keys=[(G, "observation")], out_keys=[(G, "param")])
    if tanh_delta:  # as learners.py builds it
        actor: nn.Module = ProbabilisticActor(
            module=net_module, spec=spec, in_keys=[(G, "param")], out_keys=[(G, "action")],
            distribution_class=TanhDelta, distribution_kwargs={"low": spec.space.low, "high": spec.space.high},
            return_log_prob=False)
    else:
        actor = TensorDictSequential(net_module, TanhModule(in_keys=[(G, "param")], out_keys=[(G, "action")], spec=spec))
    # GroupedMLP concatenates its inputs itself: no separate cat module is needed
    critic = TensorDictModule(critic_net, in_keys=[(G, "observation"), (G, "action")],
                              out_keys=[(G, "state_action_value")])
    return actor, critic


@pytest.mark.parametrize("centralized", [False, True])
@pytest.mark.parametrize("tanh_delta", [True, False])
def test_ddpg_loss(centralized: bool, tanh_delta: bool) -> None:
    torch.manual_seed(2)
    spec, td = _specs_and_data(16)
    actor, critic = _actor_critic(centralized, tanh_delta, spec)
    loss = DDPGLoss(actor_network=actor, value_network=critic, delay_actor=True, delay_value=True, loss_function="l2")
    loss.set_keys(state_action_value=(G, "state_action_value"), reward=(G, "reward"), done=(G, "done"),
                  terminated=(G, "terminated"))
    loss.make_value_estimator(ValueEstimators.TD0, gamma=0.9)
    actor_params = list(loss.actor_network_params.flatten_keys().values())
    critic_params = list(loss.value_network_params.flatten_keys().values())

    out = loss(td.clone())
    assert torch.isfinite(out["loss_actor"]) and torch.isfinite(out["loss_value"])
    # the actor loss reads the critic through detached parameters: no gradient on the critic
    out["loss_actor"].backward(retain_graph=True)
    assert all(p.grad is None or not p.grad.any() for p in critic_params)
    assert any(p.grad is not None and p.grad.any() for p in actor_params)
    for p in actor_params:
        p.grad = None
    # the value loss only reaches the critic (its target uses the target actor)
    out["loss_value"].backward()
    assert all(p.grad is None or not p.grad.any() for p in actor_params)
    assert all(p.grad is not None and p.grad.any() for p in critic_params)

    # a whole update: both optimisers step, the soft update moves the targets towards the sources
    updater = SoftUpdate(loss, tau=0.5)
    optim = torch.optim.Adam(actor_params + critic_params, lr=1e-2)
    before = [p.detach().clone() for p in critic_params]
    target_before = [p.detach().clone() for p in loss.target_value_network_params.flatten_keys().values()]
    optim.zero_grad(set_to_none=True)
    out = loss(td.clone())
    (out["loss_actor"] + out["loss_value"]).backward()
    optim.step()
    updater.step()
    assert all(not torch.equal(a, p) for a, p in zip(before, critic_params))
    target_after = list(loss.target_value_network_params.flatten_keys().values())
    for t0, t1, p in zip(target_before, target_after, critic_params):
        torch.testing.assert_close(t1, 0.5 * t0 + 0.5 * p.detach())


@pytest.mark.parametrize("centralized", [False, True])
def test_td3_loss(centralized: bool) -> None:
    torch.manual_seed(3)
    spec, td = _specs_and_data(16)
    actor, critic = _actor_critic(centralized, False, spec)
    loss = TD3Loss(actor_network=actor, qvalue_network=critic, action_spec=spec, num_qvalue_nets=2,
                   loss_function="l2", delay_actor=True, delay_qvalue=True)
    loss.set_keys(state_action_value=(G, "state_action_value"), action=(G, "action"), reward=(G, "reward"),
                  done=(G, "done"), terminated=(G, "terminated"))
    loss.make_value_estimator(ValueEstimators.TD0, gamma=0.9)
    out = loss(td.clone())
    assert torch.isfinite(out["loss_actor"]) and torch.isfinite(out["loss_qvalue"])
    (out["loss_actor"] + out["loss_qvalue"]).backward()
    q_params = list(loss.qvalue_network_params.flatten_keys().values())
    assert all(p.shape[0] == 2 for p in q_params)  # the two Q networks, stacked
    assert all(p.grad is not None and p.grad[0].any() and p.grad[1].any() for p in q_params)
    # the vmapped twin-Q evaluation (what TD3Loss does) equals running each Q network on its own
    critic_net = critic.module
    params = loss.qvalue_network_params.detach()
    x = torch.randn(5, N_AGENTS, OBS + 1)

    def q(p: TensorDict, inp: torch.Tensor) -> torch.Tensor:
        with p.to_module(critic):
            return critic_net(inp)

    stacked = torch.vmap(q, (0, None))(params, x)
    for k in range(2):
        with params[k].to_module(critic):
            torch.testing.assert_close(stacked[k], critic_net(x))
    SoftUpdate(loss, tau=0.1).step()
