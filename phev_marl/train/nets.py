"""A per-agent MLP that runs every agent in one batched matrix product per layer.

:class:`GroupedMLP` is a drop-in for :class:`torchrl.modules.MultiAgentMLP` with unshared
parameters: same constructor meaning, same ``[..., n_agents, features]`` inputs and outputs, but it
keeps each layer's weights as one ``[n_agents, in, out]`` parameter and computes the layer with a
single :func:`torch.baddbmm` over the agent dimension, instead of running a template network under
:func:`torch.vmap` with :meth:`~tensordict.TensorDictBase.to_module` parameter swapping on every call.

Why it exists (``benchmarks/bench_update.py``; 2-core machine shared with other jobs, one torch
thread, two agents, 3 x 64 ReLU actor and critic, medians of interleaved rounds in a quiet phase):
``MultiAgentMLP`` runs its template network under ``vmap`` with a parameter swap on every call, and
``DDPGLoss`` makes five such calls per update plus their backward. A whole two-agent DDPG update
(replay sample, losses, backward, two Adam steps, soft target update) at batch 64 drops from 7.4 ms
to 4.3 ms with ``GroupedMLP`` as a pure drop-in (2.75 ms with the other changes the benchmark calls
``lean``; plain PyTorch 1.6 ms); at batch 1024 from 14.9 ms to 10.0 ms (lean 8.0 ms, plain 6.6 ms),
that is from 69 k to 102 k (lean 128 k) sampled transitions per second; lean reaches 153 k at batch
4096. The actor forward for one env drops from 570 us to 240 us (76 us with ``TanhModule`` instead
of ``TanhDelta``). With identical weights it gives the same outputs as ``MultiAgentMLP`` (checked
in ``tests/test_nets.py``).

The parameters are plain :class:`torch.nn.Parameter` attributes (``weight_0``, ``bias_0``, ...), so
``TensorDict.from_module`` / ``to_module`` (what ``DDPGLoss``, ``TD3Loss`` and ``SoftUpdate`` use
to swap in detached or target parameters) and ``torch.vmap`` over stacked parameter sets (what
``TD3Loss`` does for its two Q networks) work on it. State dicts are not interchangeable with
``MultiAgentMLP``'s (see :meth:`GroupedMLP.load_multi_agent_mlp` to copy weights across).

Example:
    >>> import torch
    >>> net = GroupedMLP(n_agent_inputs=3, n_agent_outputs=1, n_agents=2, centralized=False,
    ...                  share_params=False, depth=3, num_cells=64, activation_class=torch.nn.ReLU)
    >>> net(torch.zeros(5, 2, 3)).shape
    torch.Size([5, 2, 1])
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn
from torchrl.objectives import SoftUpdate

__all__ = ["ForeachSoftUpdate", "GroupedMLP", "mlp_layers"]

_INPLACE: dict[type[nn.Module], str] = {nn.ReLU: "relu", nn.Tanh: "tanh", nn.ELU: "elu", nn.LeakyReLU: "leaky_relu"}
"""Activation classes whose in-place form is autograd-safe (the backward reads the output), and their
names in an exported policy (:func:`mlp_layers`)."""


def mlp_layers(net: nn.Module) -> tuple[list[tuple[np.ndarray, np.ndarray]], str, float]:
    """The layers of a plain actor MLP (``Linear``, activation, ..., ``Linear``) as float32 ``(W (in, out), b)``
    pairs, and its hidden activation's name and parameter (``leaky_relu``'s slope, ``elu``'s alpha, else 0).

    Raises:
        ValueError: the net has another layer type, mixed activations or not that pattern.
    """
    mods = [m for m in net.modules() if not isinstance(m, nn.Sequential)] if isinstance(net, nn.Sequential) else [net]
    layers: list[tuple[np.ndarray, np.ndarray]] = []
    acts: set[tuple[str, float]] = set()
    expect_linear = True
    for m in mods:
        if isinstance(m, nn.Linear):
            if not expect_linear:
                raise ValueError(f"cannot export {type(net).__name__}: two Linear layers without an activation between.")
            w = m.weight.detach().to(torch.float32).cpu().numpy().T.copy()
            b = (m.bias.detach().to(torch.float32).cpu().numpy().copy() if m.bias is not None
                 else np.zeros(w.shape[1], np.float32))
            layers.append((w, b))
            expect_linear = False
        elif type(m) in _INPLACE:
            if expect_linear:
                raise ValueError(f"cannot export {type(net).__name__}: an activation that follows no Linear layer.")
            name = _INPLACE[type(m)]
            param = float(m.negative_slope) if name == "leaky_relu" else float(m.alpha) if name == "elu" else 0.0
            acts.add((name, param))
            expect_linear = True
        else:
            raise ValueError(f"cannot export a {type(m).__name__} layer; exported actors are MLPs of Linear layers "
                             f"and one of {sorted(set(_INPLACE.values()))}.")
    if not layers or expect_linear:
        raise ValueError(f"cannot export {type(net).__name__}: an actor MLP must end with a Linear layer.")
    if len(acts) > 1:
        raise ValueError(f"cannot export an MLP with several hidden activations {sorted(acts)}.")
    name, param = acts.pop() if acts else ("relu", 0.0)  # one layer: no hidden activation
    return layers, name, param


class GroupedMLP(nn.Module):
    """Multi-agent MLP with one ``[n_agents, in, out]`` weight tensor per layer.

    Layer ``l`` computes, for every agent ``i`` at once, ``h_i <- act(h_i @ W_l[i] + b_l[i])``
    (one :func:`torch.baddbmm` over the agent dimension); the last layer has no activation, as in
    :class:`torchrl.modules.MLP`. Weights and biases are initialised like :class:`torch.nn.Linear`
    (uniform in ``+-1/sqrt(fan_in)``), independently per agent.

    Args:
        n_agent_inputs: input features of each agent.
        n_agent_outputs: output features of each agent.
        n_agents: number of agents (the size of dimension ``-2`` of inputs and outputs).
        centralized: if True, each agent's network sees every agent's inputs, flattened
            (``n_agents * n_agent_inputs`` features, agent-major, as ``MultiAgentMLP``);
            otherwise agent ``i`` sees only ``inputs[..., i, :]``.
        share_params: if True, all agents use one set of parameters (stored with a leading
            dimension of 1 and broadcast); a centralised shared network then gives every agent
            the same output, expanded over the agent dimension, as ``MultiAgentMLP`` does.
        depth: number of hidden layers. With ``num_cells=None`` each has 32 cells; with
            ``depth=None`` and ``num_cells=None`` the network is one linear layer.
        num_cells: cells of every hidden layer (an int, with ``depth`` given) or one entry per
            hidden layer.
        activation_class: activation after every hidden layer (instantiated once per layer).
        device: device of the parameters.
        dtype: dtype of the parameters (default: torch's default dtype).

    Raises:
        ValueError: on a depth / num_cells mismatch or non-positive sizes.
    """

    def __init__(
        self,
        n_agent_inputs: int,
        n_agent_outputs: int,
        n_agents: int,
        *,
        centralized: bool,
        share_params: bool = False,
        depth: int | None = None,
        num_cells: int | Sequence[int] | None = None,
        activation_class: type[nn.Module] = nn.Tanh,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__()
        if n_agent_inputs is None or int(n_agent_inputs) <= 0:
            raise ValueError(f"n_agent_inputs must be a positive int (no lazy init), got {n_agent_inputs!r}.")
        if int(n_agent_outputs) <= 0 or int(n_agents) <= 0:
            raise ValueError(f"n_agent_outputs and n_agents must be positive, got {n_agent_outputs}, {n_agents}.")
        if num_cells is None:
            cells = [] if depth is None else [32] * int(depth)
        elif isinstance(num_cells, Sequence):
            cells = [int(c) for c in num_cells]
            if depth is not None and len(cells) != int(depth):
                raise ValueError(f"depth={depth} does not match num_cells={list(num_cells)}.")
        else:
            if depth is None:
                raise ValueError("An int num_cells needs depth.")
            cells = [int(num_cells)] * int(depth)
        if any(c <= 0 for c in cells):
            raise ValueError(f"num_cells must be positive, got {cells}.")

        self.n_agents = int(n_agents)
        self.n_agent_inputs = int(n_agent_inputs)
        self.n_agent_outputs = int(n_agent_outputs)
        self.centralized = bool(centralized)
        self.share_params = bool(share_params)
        self.num_cells = cells
        self.depth = len(cells)
        self.activation_class = activation_class
        in_features = self.n_agent_inputs * (self.n_agents if self.centralized else 1)
        self.in_features = in_features
        sizes = [in_features, *cells, self.n_agent_outputs]
        self.layer_sizes: list[tuple[int, int]] = list(zip(sizes[:-1], sizes[1:]))
        n_sets = 1 if self.share_params else self.n_agents
        factory: dict[str, Any] = {"device": device, "dtype": dtype}
        for i, (fan_in, fan_out) in enumerate(self.layer_sizes):
            self.register_parameter(f"weight_{i}", nn.Parameter(torch.empty(n_sets, fan_in, fan_out, **factory)))
            self.register_parameter(f"bias_{i}", nn.Parameter(torch.empty(n_sets, 1, fan_out, **factory)))
        self.activations = nn.ModuleList(activation_class() for _ in cells)
        # The hidden activations run in place on the fresh baddbmm output when autograd allows it
        # (their backward reads the result, not the input; baddbmm's backward needs neither).
        self._inplace = _INPLACE.get(activation_class, "")
        self._n_layers = len(self.layer_sizes)
        self.reset_parameters()

    @property
    def n_layers(self) -> int:
        """Number of linear layers (``depth + 1``)."""
        return self._n_layers

    def weight(self, layer: int) -> torch.Tensor:
        """The ``[n_sets, in, out]`` weight of a layer (``n_sets`` is 1 with shared parameters)."""
        return getattr(self, f"weight_{layer}")

    def bias(self, layer: int) -> torch.Tensor:
        """The ``[n_sets, 1, out]`` bias of a layer."""
        return getattr(self, f"bias_{layer}")

    def reset_parameters(self) -> None:
        """Re-draw every weight and bias like ``nn.Linear``: uniform in ``+-1/sqrt(fan_in)``."""
        with torch.no_grad():
            for i, (fan_in, _) in enumerate(self.layer_sizes):
                bound = 1.0 / math.sqrt(fan_in)
                self.weight(i).uniform_(-bound, bound)
                self.bias(i).uniform_(-bound, bound)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        """Run every agent's MLP.

        Args:
            *inputs: tensors of shape ``[*batch, n_agents, f_k]``, concatenated along the last
                dimension (as ``MultiAgentMLP`` does) to ``n_agent_inputs`` features.

        Returns:
            A tensor of shape ``[*batch, n_agents, n_agent_outputs]``.

        Raises:
            ValueError: if dimension ``-2`` is not ``n_agents`` or the feature size is wrong.
        """
        x = inputs[0] if len(inputs) == 1 else torch.cat(inputs, dim=-1)
        n = self.n_agents
        if x.dim() < 2 or x.shape[-2] != n or x.shape[-1] != self.n_agent_inputs:
            raise ValueError(f"GroupedMLP expected inputs of shape [..., {n}, {self.n_agent_inputs}], got "
                             f"{tuple(x.shape)}.")
        batch = x.shape[:-2]
        b = math.prod(batch)
        if self.share_params:
            return self._forward_shared(x, batch, b)
        if self.centralized:
            # every agent's network reads the same flattened joint input: [n, B, n*f] (a stride-0 view)
            h = x.reshape(1, b, self.in_features).expand(n, b, self.in_features)
        else:
            h = x.reshape(b, n, self.n_agent_inputs).transpose(0, 1)  # [n, B, f]
        last = self._n_layers - 1
        for i in range(self._n_layers):
            h = torch.baddbmm(getattr(self, f"bias_{i}"), h, getattr(self, f"weight_{i}"))
            if i < last:
                h = self._activate(i, h)
        return h.transpose(0, 1).reshape(*batch, n, self.n_agent_outputs)

    def _forward_shared(self, x: torch.Tensor, batch: torch.Size, b: int) -> torch.Tensor:
        """One parameter set for all agents: plain matmuls over ``[B, n, f]`` (or ``[B, n*f]``)."""
        n = self.n_agents
        h = x.reshape(b, self.in_features) if self.centralized else x.reshape(b * n, self.n_agent_inputs)
        last = self._n_layers - 1
        for i in range(self._n_layers):
            h = torch.addmm(getattr(self, f"bias_{i}")[0], h, getattr(self, f"weight_{i}")[0])
            if i < last:
                h = self._activate(i, h)
        if self.centralized:
            return h.reshape(*batch, 1, self.n_agent_outputs).expand(*batch, n, self.n_agent_outputs)
        return h.reshape(*batch, n, self.n_agent_outputs)

    def _activate(self, layer: int, h: torch.Tensor) -> torch.Tensor:
        """The hidden activation of ``layer`` on ``h`` (a fresh tensor), in place where safe."""
        kind = self._inplace
        if kind == "relu":
            return torch.relu_(h)
        if kind == "tanh":
            return torch.tanh_(h)
        if kind == "elu":
            return nn.functional.elu_(h, self.activations[layer].alpha)
        if kind == "leaky_relu":
            return nn.functional.leaky_relu_(h, self.activations[layer].negative_slope)
        return self.activations[layer](h)

    def agent_mlps(self) -> list[nn.Sequential]:
        """Detached per-agent copies as plain ``nn.Sequential`` MLPs (``Linear``, activation, ...).

        Agent ``i``'s copy maps ``[..., in_features]`` to ``[..., n_agent_outputs]``; for a
        centralised network its input is the flattened ``[..., n_agents * n_agent_inputs]``. Useful
        for fast single-sample evaluation outside TorchRL. With shared parameters all copies are
        equal.

        Returns:
            One module per agent, in agent order, in eval mode, not sharing memory with this module.
        """
        copies = []
        for agent in range(self.n_agents):
            k = 0 if self.share_params else agent
            layers: list[nn.Module] = []
            for i, (fan_in, fan_out) in enumerate(self.layer_sizes):
                # skip_init: no draw from torch's global generator (evaluating a policy must not
                # change the training run's random stream; tests/test_train.py checks it).
                lin = nn.utils.skip_init(nn.Linear, fan_in, fan_out, device=self.weight(i).device,
                                         dtype=self.weight(i).dtype)
                with torch.no_grad():
                    lin.weight.copy_(self.weight(i)[k].T)
                    lin.bias.copy_(self.bias(i)[k, 0])
                layers.append(lin)
                if i < self._n_layers - 1:
                    layers.append(copy.deepcopy(self.activations[i]))
            copies.append(nn.Sequential(*layers).eval())
        return copies

    @torch.no_grad()
    def load_agent_mlps(self, mlps: Sequence[nn.Module]) -> None:
        """Copy weights in from per-agent MLPs whose ``nn.Linear`` layers match this network's.

        Args:
            mlps: one module per parameter set (``n_agents``, or 1 with shared parameters), each
                holding ``n_layers`` ``nn.Linear`` layers in order (e.g. ``torchrl.modules.MLP``).

        Raises:
            ValueError: if the number of modules or their layer shapes do not match.
        """
        n_sets = 1 if self.share_params else self.n_agents
        if len(mlps) != n_sets:
            raise ValueError(f"Expected {n_sets} modules, got {len(mlps)}.")
        for k, mlp in enumerate(mlps):
            linears = [m for m in mlp.modules() if isinstance(m, nn.Linear)]
            if [(m.in_features, m.out_features) for m in linears] != self.layer_sizes:
                raise ValueError(f"Module {k} has linear layers {[(m.in_features, m.out_features) for m in linears]}, "
                                 f"expected {self.layer_sizes}.")
            for i, lin in enumerate(linears):
                self.weight(i)[k].copy_(lin.weight.T)
                self.bias(i)[k, 0].copy_(lin.bias)

    @torch.no_grad()
    def load_multi_agent_mlp(self, mlp: nn.Module) -> None:
        """Copy the weights of a ``torchrl.modules.MultiAgentMLP`` with the same layout.

        Args:
            mlp: a ``MultiAgentMLP`` with the same ``n_agents``, ``centralized``, ``share_params``
                and layer sizes.
        """
        if self.share_params:
            self.load_agent_mlps([mlp.get_stateful_net(copy=True)])
        else:
            self.load_agent_mlps([_stateful_agent_net(mlp, i) for i in range(self.n_agents)])

    def extra_repr(self) -> str:
        """Sizes and mode, for ``print``."""
        return (f"n_agents={self.n_agents}, layers={self.layer_sizes}, centralized={self.centralized}, "
                f"share_params={self.share_params}, activation={self.activation_class.__name__}")


def _stateful_agent_net(mlp: Any, agent: int) -> nn.Module:
    """Agent ``agent``'s network of an unshared ``MultiAgentMLP`` as a stateful module (a copy)."""
    net = copy.deepcopy(mlp._empty_net)
    mlp.params[agent].detach().clone().to_module(net)
    return net


class ForeachSoftUpdate(SoftUpdate):
    """TorchRL's ``SoftUpdate`` whose ``step`` lerps every target in one ``torch._foreach_lerp_`` call
    (0.1-0.2 ms an update less than one lerp per parameter, benchmarks/bench_update.py); the same
    arithmetic: ``target <- target + tau * (source - target)``."""

    def step(self) -> None:
        """Move every target parameter ``tau`` of the way to its source."""
        if not self.initialized:
            raise RuntimeError("ForeachSoftUpdate must be initialised (init_()) before step().")
        for name in self._target_names:
            getattr(self.loss_module, name)
        sources, targets = [], []
        for key, source in self._sources.items(True, True):
            key = key if isinstance(key, tuple) else (key,)
            target = self._targets.get(("target_" + key[0], *key[1:]))
            if target.requires_grad:
                raise RuntimeError("the target parameter is part of a graph.")
            sources.append(source.data)
            targets.append(target.data)
        torch._foreach_lerp_(targets, sources, 1.0 - self.eps)
