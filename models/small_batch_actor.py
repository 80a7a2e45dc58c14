"""The actor's pass for a few rows (fewer than ``trained_actor.MIN_ROWS``) in numba, with the traced graph's bits.

Why: a served step usually acts on one or two rows, and the traced graph then costs its ~40 operator dispatches
(120-210 µs on one busy core) for about 0.15 MFLOP of work. Padding to MIN_ROWS rows keeps every row on MKL's
large-batch kernel, so a row gets the same bits alone and in any batch; this pass keeps that promise without the
dispatches.

How the bits stay the same, operation by operation:
- the features (clamps, products and quotients by constants, the 2-vector norms) are the same float32 operations
  in the same order; torch's norm of two numbers is ``sqrt(fma(y, y, x·x))``;
- the two hidden layers run MKL's accumulation order as measured on its large-batch sgemm kernel: the bias first,
  then each block of 128 inputs summed from zero by fused multiply-adds and added to it;
- what numba cannot reproduce stays in torch, on buffers of exactly MIN_ROWS rows as in the padded graph: the
  log1p feature, the output layer (a 4- or 2-wide product, for which MKL uses another kernel), exp and tanh.

The accumulation order belongs to MKL and the CPU, not to torch's documentation, so nothing here is trusted
blindly: ``SmallBatchPass.verified`` runs both on probe observations (NaN, infinity and out-of-range values
included) and returns the pass only if every bit agrees on this machine; otherwise the actor keeps padding.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import numba
import numpy as np
import torch
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

from .sac import Actor

BLOCK = 128  # inputs per block of MKL's accumulation (measured on its AVX2 sgemm; verified on every load)


@intrinsic
def fma32(typingctx, a, b, c):  # type: ignore[no-untyped-def]  # numba's intrinsic protocol
    """a·b + c rounded once, in float32: LLVM's fma, explicitly (a contraction flag would leave to the compiler
    which of two products it fuses)."""
    sig = types.float32(types.float32, types.float32, types.float32)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        f32 = ir.FloatType()
        fn = builder.module.declare_intrinsic("llvm.fma", [f32], ir.FunctionType(f32, [f32, f32, f32]))
        return builder.call(fn, args)

    return sig, codegen


@numba.njit(cache=True)
def _norm2(x: np.float32, y: np.float32) -> np.float32:
    return np.sqrt(fma32(y, y, x * x))  # torch's norm of two numbers


@numba.njit(cache=True)
def _features(obs: np.ndarray, n: int, waypoint: np.ndarray, pursuers: np.ndarray, c: np.ndarray,
              feats: np.ndarray, log_in: np.ndarray, prior: np.ndarray) -> None:
    """``Features.forward`` without the log1p (its input goes to ``log_in``); c: scale, max_speed, 1e-6, 10, 300,
    4, 1 as float32."""
    scale, max_speed, tiny, ten, per, cap, one = c[0], c[1], c[2], c[3], c[4], c[5], c[6]
    d_obs = obs.shape[1]
    for i in range(n):
        for k in range(d_obs):
            v = obs[i, k]
            if np.isnan(v):
                v = np.float32(0.0)
            v = min(max(v, -ten), ten)
            feats[i, k] = v
        col = d_obs
        if waypoint[0] >= 0:
            wx = feats[i, waypoint[0]] * scale
            wy = feats[i, waypoint[0] + 1] * scale
            d = _norm2(wx, wy)
            den = max(d, tiny)
            ux, uy = wx / den, wy / den
            reach = min(d / max_speed, one)
            feats[i, col], feats[i, col + 1], feats[i, col + 2] = ux, uy, reach
            log_in[i] = d / ten
            prior[i, 0], prior[i, 1] = ux * reach, uy * reach
            col += 4  # the log1p feature's column is filled by _hidden
        for p in range(pursuers.shape[0]):
            px = feats[i, pursuers[p, 0]] * scale
            py = feats[i, pursuers[p, 0] + 1] * scale
            feats[i, col] = min(_norm2(px, py) / per, cap)
            col += 1


@numba.njit(cache=True)
def _dense_relu(x: np.ndarray, wt: np.ndarray, b: np.ndarray, block: int, acc: np.ndarray, out: np.ndarray) -> None:
    k_in, width = wt.shape
    for j in range(width):
        out[j] = b[j]
    for k0 in range(0, k_in, block):
        acc[:] = 0.0
        for k in range(k0, min(k_in, k0 + block)):
            xv = x[k]
            for j in range(width):
                acc[j] = fma32(xv, wt[k, j], acc[j])
        for j in range(width):
            out[j] = out[j] + acc[j]
    for j in range(width):
        out[j] = max(out[j], np.float32(0.0))


@numba.njit(cache=True)
def _hidden(feats: np.ndarray, n: int, log_col: int, log_out: np.ndarray, six: np.float32,
            w0t: np.ndarray, b0: np.ndarray, w1t: np.ndarray, b1: np.ndarray, block: int,
            acc: np.ndarray, h0: np.ndarray, h1: np.ndarray) -> None:
    for i in range(n):
        if log_col >= 0:
            feats[i, log_col] = log_out[i] / six
        _dense_relu(feats[i], w0t, b0, block, acc, h0)
        _dense_relu(h0, w1t, b1, block, acc, h1[i])


@numba.njit(cache=True)  # the graph rounds the product and the sum apart: no fma
def _mean_and_log_std(out: np.ndarray, n: int, prior: np.ndarray, gain: np.float32, use_prior: bool,
                      stochastic: bool, lo: np.float32, hi: np.float32, mean: np.ndarray, std: np.ndarray) -> None:
    for i in range(n):
        for j in range(2):
            m = out[i, j]
            if use_prior:
                g = gain * prior[i, j]
                m = m + g
            mean[i, j] = m
            if stochastic:
                std[i, j] = min(max(out[i, 2 + j], lo), hi)


@numba.njit(cache=True)
def _pre_tanh(mean: np.ndarray, std: np.ndarray, noise: np.ndarray, n: int, stochastic: bool,
              out: np.ndarray) -> None:
    for i in range(n):
        for j in range(2):
            if stochastic:
                s = std[i, j] * noise[i, j]
                out[i, j] = mean[i, j] + s
            else:
                out[i, j] = mean[i, j]


class SmallBatchPass:
    """``_ActionGraph``'s action for 1 to ``rows - 1`` rows; see the module's docstring."""

    def __init__(self, actor: Actor, rows: int) -> None:
        spec = actor.spec
        linears = [m for m in actor.net if isinstance(m, torch.nn.Linear)]
        if len(linears) != 3:
            raise ValueError("the small-batch pass knows the actor's three-layer MLP only")
        l0, l1, last = linears
        self.rows, self.stochastic, self.block = rows, actor.stochastic, BLOCK
        self.obs_dim, self.in_dim = spec.obs_dim, spec.in_dim
        self.waypoint = np.array([spec.waypoint[0] if spec.waypoint else -1], np.int64)
        self.pursuers = np.array([[a, b] for a, b in spec.pursuers], np.int64).reshape(-1, 2)
        self.log_col = spec.obs_dim + 3 if spec.waypoint else -1
        self.use_prior = spec.waypoint is not None
        self.gain = np.float32(spec.prior_gain)
        self.consts = np.array([spec.scale, spec.max_speed, 1e-6, 10.0, 300.0, 4.0, 1.0], np.float32)
        self.w0t = np.ascontiguousarray(l0.weight.detach().numpy().T)
        self.b0 = l0.bias.detach().numpy().copy()
        self.w1t = np.ascontiguousarray(l1.weight.detach().numpy().T)
        self.b1 = l1.bias.detach().numpy().copy()
        self.hidden = self.w1t.shape[1]
        # detached: tensors that need no gradient run without inference_mode's enter and exit on every call
        self.w2t, self.b2 = last.weight.detach().t(), last.bias.detach()
        self._local = threading.local()  # scratch buffers, one set per calling thread

    def _buffers(self) -> dict:
        bufs = getattr(self._local, "bufs", None)
        if bufs is None:
            r, out_width = self.rows, self.b2.shape[0]
            np_bufs = {"feats": np.zeros((r, self.in_dim), np.float32), "log": np.zeros(r, np.float32),
                       "prior": np.zeros((r, 2), np.float32), "acc": np.zeros(self.hidden, np.float32),
                       "h0": np.zeros(self.hidden, np.float32), "h1": np.zeros((r, self.hidden), np.float32),
                       "out": np.zeros((r, out_width), np.float32), "mean": np.zeros((r, 2), np.float32),
                       "std": np.zeros((r, 2), np.float32), "act": np.zeros((r, 2), np.float32),
                       "zero": np.zeros((r, 2), np.float32)}
            bufs = {**np_bufs, **{k + "_t": torch.from_numpy(v) for k, v in np_bufs.items()}}
            self._local.bufs = bufs
        return bufs

    def __call__(self, obs: np.ndarray, noise: np.ndarray | None) -> np.ndarray:
        """(n, obs_dim) float32 rows, n < rows -> (n, 2) float32 actions, as ``_ActionGraph`` gives them."""
        n = len(obs)
        b = self._buffers()
        obs = np.ascontiguousarray(obs, np.float32)
        _features(obs, n, self.waypoint, self.pursuers, self.consts, b["feats"], b["log"], b["prior"])
        if self.log_col >= 0:
            torch.log1p(b["log_t"], out=b["log_t"])
        _hidden(b["feats"], n, self.log_col, b["log"], np.float32(6.0), self.w0t, self.b0, self.w1t, self.b1,
                self.block, b["acc"], b["h0"], b["h1"])
        torch.addmm(self.b2, b["h1_t"], self.w2t, out=b["out_t"])
        _mean_and_log_std(b["out"], n, b["prior"], self.gain, self.use_prior, self.stochastic,
                          np.float32(-20.0), np.float32(2.0), b["mean"], b["std"])
        if self.stochastic:
            torch.exp(b["std_t"], out=b["std_t"])
        z = b["zero"] if noise is None else np.ascontiguousarray(noise, np.float32)
        _pre_tanh(b["mean"], b["std"], z, n, self.stochastic, b["act"])
        torch.tanh(b["act_t"], out=b["act_t"])
        return b["act"][:n].copy()

    def agrees(self, padded_graph: Callable[[np.ndarray, np.ndarray | None], np.ndarray]) -> bool:
        """Whether this pass gives the padded graph's bits (``LoadedActor.graph_action``) on this machine for probe
        observations: every size from 1 to rows - 1, with and without noise, NaN, infinity and values past the
        features' clamps included."""
        rng = np.random.default_rng(20261218)
        probes = rng.uniform(-1.2, 1.2, (240, self.obs_dim)).astype(np.float32)
        probes[::7] *= np.float32(1e-3)  # near the waypoint and the pursuers
        probes[3::11] *= np.float32(12.0)  # past the clamps
        probes[5, 0], probes[6, 1], probes[7, 2] = np.nan, np.inf, -np.inf
        noise = rng.standard_normal((240, 2)).astype(np.float32)
        for at, size in enumerate(k % (self.rows - 1) + 1 for k in range(48)):
            x, z = probes[(at * 5) % 225:][:size], noise[:size]
            for zz in (z, None):
                if not np.array_equal(self(x, zz), padded_graph(x, zz)):
                    return False
        return True

    @classmethod
    def verified(cls, actor: Actor, padded_graph: Callable[[np.ndarray, np.ndarray | None], np.ndarray],
                 rows: int) -> SmallBatchPass | None:
        """The pass where it ``agrees`` with the padded graph on this machine, else None (the actor keeps
        padding)."""
        try:
            small = cls(actor, rows)
        except ValueError:
            return None
        return small if small.agrees(padded_graph) else None
