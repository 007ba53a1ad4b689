"""Multi-head attention over many short sequences, in a feature-major layout, for CAID's Transformers.

CAID attends over n + 1 tokens (a handful) for every step of every sampled episode (about
10^4 sequences per update). PyTorch's CPU attention kernels pay a fixed cost per sequence and
head that dwarfs the arithmetic at that size (``scaled_dot_product_attention`` spends about 5x
longer than the whole product and softmax take). Here the batch is the innermost, contiguous
axis of the queries, keys and values, ``[D, L, N]``: a compiled (numba) loop then runs each
product, the softmax and its backward as one vector over the batch, with no per-sequence
overhead. On other devices, or dtypes numba does not handle, :func:`attention` is
``scaled_dot_product_attention``: the same values.

The layout comes for free from the projections: ``W x^T + b`` of token-major inputs
``[L * N, D]`` is already ``[D, L, N]`` (:func:`project_t`). The output comes back in
token-major rows ``[L, N, D]``, which the output projection reads as is.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
import torch
from llvmlite import ir
from numba import njit, prange, types
from numba.extending import intrinsic, overload
from torch.nn import functional as F

from cmarl_envs.core.cache import key_numba_cache_by_content, notify_first_compile

# compiled on first use: ~16 s on 2 cores with no cache, then loaded from NUMBA_CACHE_DIR
key_numba_cache_by_content()  # a copy of the same source loads the same compiled code
notify_first_compile(__name__, "CAID's attention kernel", "about 15-20 s on 2 cores")

#: batch chunks of one kernel call, shared among numba's threads
_CHUNKS = 32
_KERNEL_DTYPES = (torch.float32, torch.float64)
#: LLVM fast-math flags short of ``nnan``/``ninf`` (a NaN or inf input still comes out as NaN, not as a number)
#: and of ``reassoc`` (which would undo the exp's range reduction); the loops vectorise over the batch without them
_FASTMATH = {"nsz", "contract", "afn", "arcp"}


@intrinsic
def _int32_bits_as_float32(typingctx: Any, bits: Any) -> Any:
    """Reinterpret an int32's bits as a float32 (LLVM ``bitcast``: vectorises, unlike ``ldexp``)."""

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.bitcast(args[0], ir.FloatType())

    return types.float32(types.int32), codegen


def _exp(x: float) -> float:
    """``exp`` inside the kernels: exact for float64, :func:`_exp_float32` for float32."""
    return np.exp(x)


@overload(_exp, inline="always")
def _exp_overload(x):  # type: ignore[no-untyped-def]  (numba matches its signature to the stub's: no annotations)
    if x != types.float32:
        return lambda x: np.exp(x)

    def _exp_float32(x):  # type: ignore[no-untyped-def]
        # Cephes' expf: exp(x) = 2^k exp(r), |r| <= ln2 / 2 (Cody-Waite reduction), exp(r) by a degree-7
        # polynomial; relative error under 1e-7 (one float32 ulp), for the x <= 0 of a max-subtracted
        # softmax. numba's own float32 exp is a scalar libm call, about 10x slower here.
        if x < np.float32(-87.0):  # exp underflows to about 1e-38; NaN passes on to the polynomial
            x = np.float32(-87.0)
        k = np.floor(x * np.float32(1.44269504088896341) + np.float32(0.5))
        r = x - k * np.float32(0.693359375)
        r = r - k * np.float32(-2.12194440e-4)
        p = np.float32(1.9875691500e-4)
        p = p * r + np.float32(1.3981999507e-3)
        p = p * r + np.float32(8.3334519073e-3)
        p = p * r + np.float32(4.1665795894e-2)
        p = p * r + np.float32(1.6666665459e-1)
        p = p * r + np.float32(5.0000001201e-1)
        p = p * (r * r) + r + np.float32(1.0)
        return p * _int32_bits_as_float32(np.int32((np.int32(k) + np.int32(127)) << np.int32(23)))

    return _exp_float32


@njit(inline="always")
def _chunk_bounds(n: int, chunk: int) -> tuple[int, int]:
    """The batch range ``[lo, hi)`` of ``chunk`` (of :data:`_CHUNKS`), possibly empty."""
    size = (n + _CHUNKS - 1) // _CHUNKS
    lo = min(n, chunk * size)
    return lo, min(n, lo + size)


@njit(cache=True, fastmath=_FASTMATH, parallel=True, boundscheck=False)
def _forward_kernel(  # noqa: C901 (a compiled loop nest)
    q: np.ndarray, k: np.ndarray, v: np.ndarray, n_heads: int, scale: float
) -> tuple[np.ndarray, np.ndarray]:
    """``softmax(q k^T * scale) v`` per head; q ``[D, Lq, N]``, k, v ``[D, Lk, N]``.

    :return: the output in token-major rows ``[Lq, N, D]`` (what the output projection reads) and
        the attention weights ``[h, Lq, Lk, N]`` (for the backward).
    """
    d, lq, n = q.shape
    lk = k.shape[1]
    dh = d // n_heads
    out = np.empty((lq, n, d), q.dtype)
    p = np.empty((n_heads, lq, lk, n), q.dtype)
    for chunk in prange(_CHUNKS):
        lo, hi = _chunk_bounds(n, chunk)
        w = hi - lo
        if w <= 0:
            continue
        top = np.empty(w, q.dtype)
        total = np.empty(w, q.dtype)
        acc = np.empty((dh, w), q.dtype)  # one head's output for the chunk, batch-contiguous
        for a in range(n_heads):
            for i in range(lq):
                top[:] = -np.inf
                for j in range(lk):
                    s = p[a, i, j, lo:hi]
                    s[:] = 0
                    for c in range(a * dh, (a + 1) * dh):
                        qc, kc = q[c, i, lo:hi], k[c, j, lo:hi]
                        for x in range(w):
                            s[x] += qc[x] * kc[x]
                    for x in range(w):
                        s[x] *= scale
                        top[x] = max(top[x], s[x])
                total[:] = 0
                for j in range(lk):
                    s = p[a, i, j, lo:hi]
                    for x in range(w):
                        s[x] = _exp(s[x] - top[x])
                        total[x] += s[x]
                for x in range(w):
                    total[x] = 1 / total[x]
                acc[:] = 0
                for j in range(lk):
                    s = p[a, i, j, lo:hi]
                    for x in range(w):
                        s[x] *= total[x]
                    for c in range(dh):
                        ac, vc = acc[c], v[a * dh + c, j, lo:hi]
                        for x in range(w):
                            ac[x] += s[x] * vc[x]
                for x in range(w):
                    for c in range(dh):
                        out[i, lo + x, a * dh + c] = acc[c, x]
    return out, p


@njit(cache=True, fastmath=_FASTMATH, parallel=True, boundscheck=False)
def _backward_kernel(  # noqa: C901 (a compiled loop nest)
    q: np.ndarray, k: np.ndarray, v: np.ndarray, p: np.ndarray, grad_out: np.ndarray, scale: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gradients of :func:`_forward_kernel` w.r.t. q, k and v, from the saved weights ``p``.

    ``dV = P^T dO``; ``dS = P * (dO V^T - rowsum(P * dO V^T)) * scale``; ``dQ = dS K``; ``dK = dS^T Q``.

    :param grad_out: ``[Lq, N, D]``, as the output.
    """
    d, lq, n = q.shape
    n_heads, _, lk, _ = p.shape
    dh = d // n_heads
    gq = np.zeros((d, lq, n), q.dtype)
    gk = np.zeros((d, lk, n), q.dtype)
    gv = np.zeros((d, lk, n), q.dtype)
    for chunk in prange(_CHUNKS):
        lo, hi = _chunk_bounds(n, chunk)
        w = hi - lo
        if w <= 0:
            continue
        dp = np.empty((lk, w), q.dtype)
        row = np.empty(w, q.dtype)
        go = np.empty((dh, w), q.dtype)  # one head's output gradient for the chunk, batch-contiguous
        for a in range(n_heads):
            for i in range(lq):
                for x in range(w):
                    for c in range(dh):
                        go[c, x] = grad_out[i, lo + x, a * dh + c]
                row[:] = 0
                for j in range(lk):
                    pj, dpj = p[a, i, j, lo:hi], dp[j]
                    dpj[:] = 0
                    for c in range(dh):
                        goc, vc, gvc = go[c], v[a * dh + c, j, lo:hi], gv[a * dh + c, j, lo:hi]
                        for x in range(w):
                            dpj[x] += goc[x] * vc[x]
                            gvc[x] += pj[x] * goc[x]
                    for x in range(w):
                        row[x] += pj[x] * dpj[x]
                for j in range(lk):
                    pj, dpj = p[a, i, j, lo:hi], dp[j]
                    for x in range(w):
                        dpj[x] = pj[x] * (dpj[x] - row[x]) * scale
                    for c in range(a * dh, (a + 1) * dh):
                        kc, qc, gqc, gkc = k[c, j, lo:hi], q[c, i, lo:hi], gq[c, i, lo:hi], gk[c, j, lo:hi]
                        for x in range(w):
                            gqc[x] += dpj[x] * kc[x]
                            gkc[x] += dpj[x] * qc[x]
    return gq, gk, gv


def _start_numba_threads() -> None:
    """Start numba's thread pool now, with torch's thread count as it was before.

    Numba's OpenMP layer sets the process's OpenMP thread count to the size of its pool when
    it starts the pool, and torch reads that count as its own: a user's
    ``torch.set_num_threads(1)`` made before the first kernel call would silently become
    ``NUMBA_NUM_THREADS`` torch threads (plus as many of numba's), several times slower per
    update on a loaded 2-core machine. Starting the pool at import and putting torch's count
    back keeps every later ``torch.set_num_threads`` in force.
    """
    n = torch.get_num_threads()
    numba.get_num_threads()  # starts the pool
    if torch.get_num_threads() != n:
        torch.set_num_threads(n)


_start_numba_threads()


def _run_kernel(kernel: Any, *args: Any) -> Any:
    """``kernel(*args)`` on as many numba threads as torch has (``torch.set_num_threads`` governs both)."""
    numba.set_num_threads(max(1, min(torch.get_num_threads(), numba.config.NUMBA_NUM_THREADS)))
    return kernel(*args)


class _KernelAttention(torch.autograd.Function):
    """:func:`_forward_kernel` and :func:`_backward_kernel` as an autograd function (CPU tensors)."""

    @staticmethod
    def forward(ctx: Any, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, n_heads: int) -> torch.Tensor:
        q, k, v = (x.detach().contiguous() for x in (q, k, v))
        # in the inputs' dtype: a float64 scale would turn the float32 kernel's loops into conversions
        scale = q.numpy().dtype.type(1.0 / math.sqrt(q.shape[0] // n_heads))
        out, p = _run_kernel(_forward_kernel, q.numpy(), k.numpy(), v.numpy(), n_heads, scale)
        ctx.save_for_backward(q, k, v, torch.from_numpy(p))
        ctx.scale = scale
        return torch.from_numpy(out)

    @staticmethod
    def backward(ctx: Any, grad_out: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        q, k, v, p = ctx.saved_tensors
        grads = _run_kernel(
            _backward_kernel, q.numpy(), k.numpy(), v.numpy(), p.numpy(), grad_out.contiguous().numpy(), ctx.scale
        )
        return (*(torch.from_numpy(g) for g in grads), None)


def _sdpa(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, n_heads: int) -> torch.Tensor:
    """:func:`attention` through ``scaled_dot_product_attention`` (any device)."""
    d, lq, n = q.shape
    dh = d // n_heads

    def heads(x: torch.Tensor) -> torch.Tensor:  # [D, L, N] -> [N, h, L, dh]
        return x.reshape(n_heads, dh, x.shape[1], n).permute(3, 0, 2, 1)

    out = F.scaled_dot_product_attention(heads(q), heads(k), heads(v))  # [N, h, Lq, dh]
    return out.permute(2, 0, 1, 3).reshape(lq, n, d)


def attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, n_heads: int) -> torch.Tensor:
    """Multi-head scaled dot-product attention (no mask, no dropout) of N independent sequences.

    :param q: queries ``[D, Lq, N]`` (channel ``c`` belongs to head ``c // (D / n_heads)``,
        as in ``nn.MultiheadAttention``).
    :param k: keys ``[D, Lk, N]``.
    :param v: values ``[D, Lk, N]``.
    :param n_heads: h, dividing D.
    :return: the heads' outputs, concatenated, in token-major rows: ``[Lq, N, D]`` (what the
        output projection reads).
    """
    if q.device.type == "cpu" and q.dtype in _KERNEL_DTYPES and q.dtype == k.dtype == v.dtype:
        return _KernelAttention.apply(q, k, v, n_heads)
    return _sdpa(q, k, v, n_heads)


def project_t(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``F.linear(x, weight, bias)`` transposed: ``[D_out, M]`` from ``x`` ``[M, D_in]``, in one product."""
    return torch.addmm(bias.unsqueeze(1), weight, x.T)
