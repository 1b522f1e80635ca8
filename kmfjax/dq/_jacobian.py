"""The closed-form Jacobian of the regression residual ``dq_rel(D, dqlc(Q, w))`` in the weights ``w``.

The Gauss-Newton start of the regression needs ``d rel / d w``. Reverse-mode autodiff of the
``k``-fold product in ``dqlc`` builds a large graph (it was most of the KMF step's compile time);
the derivative has a short closed form instead (docs/design.md section 2, "The residual's Jacobian"):

- the rotation ``R(w) = r_1^{w_1} ... r_k^{w_k}`` with ``d r^w / dw = r^w u`` (``u = log r``, a pure
  quaternion that commutes with ``r^w``) gives ``dR / dw_j = R v_j``, ``v_j = S_j^* u_j S_j`` with
  the suffix ``S_j = r_{j+1}^{w_{j+1}} ... r_k^{w_k}``;
- ``q = r_D^* R`` and ``dq / dw_j = q v_j``; the normalised ``r = q / |q|`` has
  ``dr = (dq - r (r . dq)) / |q|``;
- the translation is linear: ``t = sum_j w_j t_j - t_D``, ``dt / dw_j = t_j``; the dual part
  ``t r / 2`` has ``d = (t_j r + t dr) / 2``;
- the sign of ``dq_canonical`` multiplies the whole column.
"""

from __future__ import annotations

import jax.numpy as jnp

from ._dual import _pure, dq_translation
from ._metric import dq_rel, dqlc
from ._quat import qcanonical, qconj, qexp, qlog, qmul
from ._safe import as_float


def dq_rel_dqlc_jacobian(D: jnp.ndarray, Q: jnp.ndarray, w: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """``rel = dq_canonical(dq_rel(D, dqlc(Q, w)))`` and its Jacobian ``d rel / d w``.

    ``D: (..., 8)`` unit DQs, ``Q: (..., k, 8)`` unit DQs, ``w: (..., k)`` (broadcast against the
    leading axes). Returns ``rel (..., 8)`` (computed as by those functions) and ``J (..., 8, k)``.
    Equals ``jax.jacrev`` of the same expression up to rounding, away from the measure-zero set where
    the canonical sign flips (``tests/test_dq_jacobian.py``).
    """
    Q = as_float(Q)
    D = jnp.asarray(D, Q.dtype)
    k = Q.shape[-2]
    w = jnp.broadcast_to(jnp.asarray(w, Q.dtype), Q.shape[:-1])
    raw = dq_rel(D, dqlc(Q, w))
    sign = jnp.where(raw[..., :1] < 0, -1.0, 1.0).astype(Q.dtype)  # dq_canonical's flip
    rel = sign * raw

    u = qlog(qcanonical(Q[..., :4]))  # (..., k, 4), pure
    rw = qexp(w[..., None] * u)  # r_j^{w_j}, as in dqlc
    suffixes = [jnp.zeros_like(rw[..., 0, :]).at[..., 0].set(1.0)]
    for j in range(k - 1, 0, -1):
        suffixes.append(qmul(rw[..., j, :], suffixes[-1]))
    S = jnp.stack(suffixes[::-1], axis=-2)  # (..., k, 4): S_j = rw_{j+1} ... rw_{k-1}
    v = qmul(qconj(S), qmul(u, S))  # (..., k, 4), pure
    R = qmul(rw[..., 0, :], S[..., 0, :])

    q = qmul(qconj(D[..., :4]), R)  # (..., 4)
    nq = jnp.sqrt(jnp.sum(q * q, axis=-1, keepdims=True))
    r = q / nq
    dq = qmul(q[..., None, :], v)  # (..., k, 4)
    dr = (dq - r[..., None, :] * jnp.sum(r[..., None, :] * dq, axis=-1, keepdims=True)) / nq[..., None, :]

    dt = dq_translation(Q)  # (..., k, 3): dt / dw_j
    t = jnp.sum(w[..., None] * dt, axis=-2) - dq_translation(D)  # (..., 3)
    ddual = 0.5 * (qmul(_pure(dt), r[..., None, :]) + qmul(_pure(t)[..., None, :], dr))
    J = sign[..., None, :] * jnp.concatenate([dr, ddual], axis=-1)  # (..., k, 8)
    return rel, jnp.swapaxes(J, -1, -2)
