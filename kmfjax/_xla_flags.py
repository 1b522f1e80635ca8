"""XLA flags that make MJX usable on the CPU with jaxlib 0.10 (docs/design.md section 6).

Measured here (2 cores, jaxlib 0.10.2, mujoco-mjx 3.17): without
``--xla_cpu_use_fusion_emitters=false`` a jitted ``mjx.kinematics`` of
``continuum9`` took 38.6 s to compile and 23.6 s per call; with it, 4.9 s
and 1.0 ms (jax-ml/jax#33761, google-deepmind/mujoco#2957).
``--xla_cpu_enable_concurrency_optimized_scheduler=false`` avoids a hang of
``jit(vmap(scan(mjx.step)))`` at batch >= 1,023.

The flags are added only for the jaxlib versions in ``FLAG_VERSIONS`` (those
they were measured with): XLA aborts at start-up on a flag it does not know,
and jaxlib 0.11 no longer has ``--xla_cpu_use_fusion_emitters``.

Rules: both flags are ``xla_cpu_*`` flags, so they change only the CPU
backend's compiler (a GPU backend is unaffected). A flag that the user set in
``XLA_FLAGS`` (with any value) is left as the user set it; ``KMFJAX_XLA_FLAGS=0``
turns the whole mechanism off. XLA reads ``XLA_FLAGS`` once, when the first
backend starts, so this runs at ``import kmfjax``; if a backend was already
started, a warning says the flags could not be applied.
"""

from __future__ import annotations

import os
import re
import warnings

CPU_FLAGS = (
    "--xla_cpu_use_fusion_emitters=false",
    "--xla_cpu_enable_concurrency_optimized_scheduler=false",
)


# jaxlib (major, minor) versions that have these flags and need them.
FLAG_VERSIONS = ((0, 10),)


def jaxlib_version() -> tuple[int, int] | None:
    """The installed jaxlib's ``(major, minor)``, read without importing it (``None`` if unknown)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        parts = re.findall(r"\d+", version("jaxlib"))
    except PackageNotFoundError:
        return None
    return (int(parts[0]), int(parts[1])) if len(parts) >= 2 else None


def _flag_name(flag: str) -> str:
    return flag.split("=", 1)[0]


def _backends_started() -> bool:
    from kmfjax._compat import jax_backends_started

    return jax_backends_started()


def configure(version: tuple[int, int] | None = None) -> list[str]:
    """Add the missing CPU flags to ``XLA_FLAGS`` (for jaxlib ``version``, default the installed
    one); returns the flags added."""
    if os.environ.get("KMFJAX_XLA_FLAGS", "1").strip().lower() in ("0", "false", "no", "off"):
        return []
    if (version or jaxlib_version()) not in FLAG_VERSIONS:
        return []
    current = os.environ.get("XLA_FLAGS", "")
    present = {_flag_name(f) for f in current.split()}
    missing = [f for f in CPU_FLAGS if _flag_name(f) not in present]
    if not missing:
        return []
    if _backends_started():
        warnings.warn(
            "kmfjax: JAX was initialised before kmfjax was imported, so the CPU flags "
            f"{' '.join(missing)} could not be applied; MJX may be very slow on the CPU. "
            "Import kmfjax first, or set them in XLA_FLAGS yourself.",
            RuntimeWarning,
            stacklevel=3,
        )
        return []
    os.environ["XLA_FLAGS"] = " ".join([current, *missing]).strip()
    return missing


APPLIED = configure()
