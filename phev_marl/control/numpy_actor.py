"""The exported actor in numpy: the MLPs of a learned policy, fused, with numpy alone.

:class:`NumpyActor` runs a ``multi``, ``single`` or ``joint`` actor as the torch policy computes it
(``benchmarks/bench_policy.py`` times it; the tests compare it with the TorchRL policy).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

__all__ = ["ACTIVATIONS", "NumpyActor"]

ACTIVATIONS: tuple[str, ...] = ("relu", "tanh", "elu", "leaky_relu")
"""Hidden-layer activations an exported MLP may use (``agent.activation``)."""



def _activation(name: str, param: float) -> Callable[[np.ndarray, np.ndarray], None]:
    """In-place activation ``h <- act(h)`` (``tmp``: a scratch buffer of ``h``'s shape), as torch computes it."""
    if name == "relu":
        return lambda h, tmp: np.maximum(h, 0.0, out=h)
    if name == "tanh":
        return lambda h, tmp: np.tanh(h, out=h)
    if name == "leaky_relu":  # max(h, slope * h) for 0 <= slope <= 1
        slope = np.float32(param)

        def leaky(h: np.ndarray, tmp: np.ndarray) -> None:
            np.multiply(h, slope, out=tmp)
            np.maximum(h, tmp, out=h)

        return leaky
    if name == "elu":  # h if h > 0 else alpha * expm1(h)
        alpha = np.float32(param)

        def elu(h: np.ndarray, tmp: np.ndarray) -> None:
            np.minimum(h, 0.0, out=tmp)
            np.expm1(tmp, out=tmp)
            tmp *= alpha
            np.maximum(h, 0.0, out=h)
            h += tmp

        return elu
    raise ValueError(f"activation must be one of {list(ACTIVATIONS)}, got {name!r}.")


class NumpyActor:
    """The exported actor in numpy: observation ``(N, F)`` float32 -> env actions ``(N, 2)`` float64.

    Both agents' MLPs of a ``multi`` policy are fused into one: the first layers side by side (both
    agents see the same observation), the later ones block-diagonal, the last one with one output
    column per agent. A zero block adds exact zeros, so the fused product equals the per-agent ones to
    float32 round-off (the order of the sums may differ). With ``relu``, ``leaky_relu`` or ``elu``
    (activations that map 1 to 1) the biases are folded into the weights: the input gets a constant
    column of ones and every hidden layer one more unit that carries it, so a layer is one
    ``np.dot`` and one activation. Buffers are allocated once per batch size; a decision for one
    vehicle is about ten numpy calls (benchmarks/bench_policy.py).

    Args:
        weights: per net, the list of ``(W (in, out), b (out,))`` float32 layers.
        activation, activation_param: the hidden activation (:data:`ACTIVATIONS`) and its parameter
            (``leaky_relu``'s slope, ``elu``'s alpha; ignored otherwise).
        system: ``multi`` (two nets, one output each), ``single`` (one net, output u_mg1) or ``joint``
            (one net, outputs [u_mg1, u_mg2]).
        low, high: the action bounds, one per action the nets give (2, or 1 for ``single``).
        mg2_rule: MG2's fixed command for ``single``.
    """

    def __init__(self, weights: Sequence[Sequence[tuple[np.ndarray, np.ndarray]]], activation: str,
                 activation_param: float, system: str, low: np.ndarray, high: np.ndarray, mg2_rule: float) -> None:
        nets = [[(np.asarray(w, np.float32), np.asarray(b, np.float32).reshape(-1)) for w, b in net] for net in weights]
        expected = 2 if system == "multi" else 1
        if len(nets) != expected:
            raise ValueError(f"a {system!r} policy needs {expected} actor net(s), got {len(nets)}.")
        depth = {len(net) for net in nets}
        if len(depth) != 1:
            raise ValueError(f"the agents' actor nets have different depths {sorted(depth)}; export cannot fuse them.")
        for net in nets:
            for w, b in net:
                if w.ndim != 2 or b.shape != (w.shape[1],):
                    raise ValueError(f"a layer needs W (in, out) and b (out,), got {w.shape} and {b.shape}.")
        self._act = _activation(activation, activation_param)
        if activation == "leaky_relu" and not 0.0 <= activation_param <= 1.0:
            raise ValueError(f"leaky_relu's slope must be in [0, 1], got {activation_param}.")
        self.system = system
        cols = 1 if system == "single" else 2
        layers = [self._fuse([net[i] for net in nets], first=i == 0) for i in range(depth.pop())]
        if system == "multi" and layers[-1][0].shape[1] != 2:
            raise ValueError(f"each agent's actor must give one action, got {layers[-1][0].shape[1] // 2}.")
        w_last, b_last = layers[-1]
        if w_last.shape[1] < cols:
            raise ValueError(f"a {system!r} actor needs at least {cols} output(s), got {w_last.shape[1]}.")
        layers[-1] = (np.ascontiguousarray(w_last[:, :cols]), np.ascontiguousarray(b_last[:cols]))
        self.n_features = int(layers[0][0].shape[0])
        self._cols = cols
        low = np.asarray(low, np.float32).reshape(-1)
        high = np.asarray(high, np.float32).reshape(-1)
        if low.size != cols or high.size != cols:
            raise ValueError(f"action bounds need {cols} entries, got low {low.size}, high {high.size}.")
        self._low, self._high = low, high
        # With bounds [-1, 1], TanhDelta's value low + (high - low) * (tanh(z) + 1) / 2 is tanh(z) to
        # round-off, inside [-1, 1]: no scaling and no clip.
        self._identity = bool(np.all(low == -1.0) and np.all(high == 1.0))
        self.mg2_rule = float(np.clip(mg2_rule, -1.0, 1.0))
        self._fold = activation in ("relu", "leaky_relu", "elu")
        self._relu = activation == "relu"
        prep = self._folded if self._fold else (lambda ls: ls)
        self.layers = prep(layers)  # both agents fused (one product per layer)
        # Per agent (multi): for large batches, where the fused layers' zero blocks would double the flops.
        self._agent_layers = [prep(list(net)) for net in nets] if system == "multi" else []
        self._n = -1
        self._pa_n = -1  # per_agent's batch size

    @staticmethod
    def _fuse(layers: list[tuple[np.ndarray, np.ndarray]], first: bool) -> tuple[np.ndarray, np.ndarray]:
        if len(layers) == 1:
            return layers[0]
        if first:  # every agent sees the same observation: the layers side by side
            w = np.concatenate([w for w, _ in layers], axis=1)
        else:
            w = np.zeros((sum(x.shape[0] for x, _ in layers), sum(x.shape[1] for x, _ in layers)), np.float32)
            r = c = 0
            for wi, _ in layers:
                w[r:r + wi.shape[0], c:c + wi.shape[1]] = wi
                r, c = r + wi.shape[0], c + wi.shape[1]
        return w, np.concatenate([b for _, b in layers])

    @staticmethod
    def _folded(layers: list[tuple[np.ndarray, np.ndarray]]) -> list[tuple[np.ndarray, None]]:
        """``[W; b]`` with a last input row of ones; hidden layers get one more unit that stays 1."""
        out: list[tuple[np.ndarray, None]] = []
        last = len(layers) - 1
        for i, (w, b) in enumerate(layers):
            extra = 0 if i == last else 1
            wa = np.zeros((w.shape[0] + 1, w.shape[1] + extra), np.float32)
            wa[:-1, :w.shape[1]] = w
            wa[-1, :w.shape[1]] = b
            if extra:
                wa[-1, -1] = 1.0  # the constant unit: act(1) = 1
            out.append((wa, None))
        return out

    SPLIT_BATCH = 64
    """From this batch size on, a ``multi`` policy runs each agent's MLP on its own (fewer flops)."""

    def _plan(self, layers: list[tuple[np.ndarray, np.ndarray | None]], n: int) -> list[tuple[Any, ...]]:
        last = len(layers) - 1
        return [(w, b, np.empty((n, w.shape[1]), np.float32), np.empty((n, w.shape[1]), np.float32), i < last)
                for i, (w, b) in enumerate(layers)]

    def _buffers(self, n: int) -> None:
        self._x = np.ones((n, self.n_features + 1), np.float32)  # with the constant column (folded biases)
        if self._agent_layers and n >= self.SPLIT_BATCH:
            self._plans = [self._plan(net, n) for net in self._agent_layers]
        else:
            self._plans = [self._plan(self.layers, n)]
        self._z2 = np.empty((n, 2), np.float32)
        self._n = n

    def _run(self, plan: list[tuple[Any, ...]], h_in: np.ndarray) -> np.ndarray:
        relu, act = self._relu, self._act
        for w, b, h, tmp, hidden in plan:
            np.dot(h_in, w, out=h)
            if b is not None:
                h += b
            if hidden:
                if relu:
                    np.maximum(h, 0.0, out=h)
                else:
                    act(h, tmp)
            h_in = h
        return h_in

    def per_agent(self, xs: Sequence[np.ndarray], out: np.ndarray | None = None) -> np.ndarray:
        """Env actions ``(N, 2)`` of a ``multi`` policy whose agents see different observations
        (``xs[i]``: agent ``i``'s ``(N, F)``, e.g. with ``agent_id`` observed): each agent's own MLP."""
        if self.system != "multi" or len(xs) != 2:
            raise ValueError(f"per_agent needs a 'multi' policy and two observations, got {self.system!r} and {len(xs)}.")
        n = xs[0].shape[0]
        if out is None:
            out = np.empty((n, 2))
        if self._pa_n != n:  # buffers once per batch size: per agent, its input and its layers' outputs
            self._pa_n = n
            self._pa = [(np.ones((n, self.n_features + 1), np.float32), self._plan(net, n)) for net in self._agent_layers]
            self._pa_z = np.empty((n, 2), np.float32)
        z = self._pa_z
        for i, (x, (buf, plan)) in enumerate(zip(xs, self._pa)):
            if x.ndim != 2 or x.shape != (n, self.n_features):
                raise ValueError(f"observations must have shape ({n}, {self.n_features}), got {x.shape}.")
            if self._fold:
                buf[:, :-1] = x
                h_in = buf
            else:
                h_in = x if x.dtype == np.float32 else x.astype(np.float32)
            z[:, i] = self._run(plan, h_in)[:, 0]
        return self._squash(z, out)

    def __call__(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Env actions ``(N, 2)`` (float64, written into ``out`` when given) for observations ``x`` (N, F)."""
        if x.ndim != 2 or x.shape[1] != self.n_features:
            raise ValueError(f"observations must have shape (N, {self.n_features}), got {x.shape}.")
        n = x.shape[0]
        if n != self._n:
            self._buffers(n)
        if self._fold:
            h_in = self._x
            h_in[:, :-1] = x
        else:
            h_in = x if x.dtype == np.float32 else x.astype(np.float32)
        if out is None:
            out = np.empty((n, 2))
        plans = self._plans
        if len(plans) == 1:  # _run, inlined (a decision for one vehicle is a few microseconds)
            for w, b, h, tmp, hidden in plans[0]:
                np.dot(h_in, w, out=h)
                if b is not None:
                    h += b
                if hidden:
                    if self._relu:
                        np.maximum(h, 0.0, out=h)
                    else:
                        self._act(h, tmp)
                h_in = h
            z = h_in
        else:  # one agent per output column
            z = self._z2
            for i, plan in enumerate(plans):
                z[:, i] = self._run(plan, h_in)[:, 0]
        return self._squash(z, out)

    def _squash(self, z: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``TanhDelta``'s deterministic value of the last layer's ``z`` into ``out`` (N, 2)."""
        cols = self._cols
        if self._identity:
            np.tanh(z, out=out if cols == 2 else out[:, :1])
        else:
            np.tanh(z, out=z)
            z += 1.0
            z *= self._high - self._low
            z /= 2.0
            z += self._low
            out[:, :cols] = z
            np.clip(out, -1.0, 1.0, out=out)
        if cols == 1:
            out[:, 1] = self.mg2_rule
        return out
