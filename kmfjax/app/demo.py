"""A short tour of the dual-quaternion kernels (``kmfjax-demo``).

Run as ``kmfjax-demo`` or ``python -m kmfjax.app.demo``. Prints the paper's
distance scale, the Table 2 target as a DQ, a ScLERP path towards it, and
the throughput of a batched ``dq_dist`` on this machine.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from kmfjax import dq as kd


def _table2_target() -> jnp.ndarray:
    """The paper's Table 2 target pose (position, ZYX yaw-pitch-roll)."""
    return kd.dq_from_pose(
        jnp.array([0.4218, 0.0240, 0.0605]), kd.euler_zyx_to_quat(jnp.array([0.6202, -0.6009, 2.7578]))
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=100_000, help="pairs for the dq_dist throughput line")
    args = parser.parse_args(argv)
    if args.batch < 1:
        parser.error("--batch must be >= 1")

    ident = kd.dq_identity()
    cm = kd.dq_from_pose(jnp.array([0.01, 0.0, 0.0]), jnp.array([1.0, 0, 0, 0]))
    deg = kd.dq_from_pose(jnp.zeros(3), kd.euler_zyx_to_quat(jnp.array([np.deg2rad(1.0), 0, 0])))
    print("dq_dist scale (paper Eq. 12):")
    print(f"  1 cm of translation -> {float(kd.dq_dist(ident, cm)):.4f}")
    print(f"  1 degree of rotation -> {float(kd.dq_dist(ident, deg)):.4f}")

    home = kd.dq_from_pose(jnp.array([0.45, 0.0, 0.0]), kd.euler_zyx_to_quat(jnp.array([0.0, 0.0, np.pi])))
    target = _table2_target()
    np.set_printoptions(precision=4, suppress=True)
    print("\nTable 2 target as vec8 [real | dual]:", np.asarray(target))
    print("continuum9 home pose -> target, ScLERP path (t, distance to target):")
    for t in np.linspace(0.0, 1.0, 5):
        p = kd.sclerp(home, target, t)
        print(f"  t={t:.2f}  dq_dist={float(kd.dq_dist(p, target)):.4f}  position={np.asarray(kd.dq_translation(p))}")

    key_p, key_q = jax.random.split(jax.random.key(0))
    p = kd.dq_normalize(jax.random.normal(key_p, (args.batch, 8)))
    q = kd.dq_normalize(jax.random.normal(key_q, (args.batch, 8)))
    dist = jax.jit(kd.dq_dist)
    dist(p, q).block_until_ready()
    start = time.perf_counter()
    reps = 5
    for _ in range(reps):
        dist(p, q).block_until_ready()
    elapsed = (time.perf_counter() - start) / reps
    print(
        f"\njit(dq_dist) over {args.batch:,} pairs on {jax.default_backend()}: "
        f"{elapsed * 1e3:.2f} ms ({args.batch / elapsed:,.0f} pairs/s)"
    )


if __name__ == "__main__":
    main()
