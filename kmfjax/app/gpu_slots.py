"""One GPU (or a few) per job for launchers that run several jobs on one machine at once.

Hydra's joblib launcher runs ``n_jobs`` worker processes side by side, each of
which would see every GPU of the machine. JAX takes 75% of the memory of every
GPU it sees when it starts, so the second worker would run out of memory. A
worker therefore *claims* ``g`` free GPUs before JAX starts (``g`` = ``KMFJAX_GPUS_PER_JOB``,
default 1): each GPU claimed is an exclusive ``flock`` on
``<lock_dir>/gpu-<id>.lock``, held until the process exits (the operating system
releases it when the process dies, however it dies), and the process's
``CUDA_VISIBLE_DEVICES`` is narrowed to the GPUs it holds. The locks are per
machine, so two sweeps on one machine do not share a GPU either.

Nothing here imports JAX; :func:`pin` must run before the first JAX
computation of the process (JAX reads ``CUDA_VISIBLE_DEVICES`` once).
"""

from __future__ import annotations

import fcntl
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

__all__ = ["visible_gpus", "claim", "pin", "gpus_per_job", "jobs_at_once", "GPUS_PER_JOB_ENV"]

#: Environment variable: GPUs per job under the joblib launcher (default 1; 0 turns pinning off).
GPUS_PER_JOB_ENV = "KMFJAX_GPUS_PER_JOB"

_held: dict[str, dict[str, object]] = {}  # lock_dir -> {gpu: open lock file}: kept for the process's life


def visible_gpus() -> list[str]:
    """The NVIDIA GPUs this process may use, as ``CUDA_VISIBLE_DEVICES`` entries.

    ``[]`` when ``JAX_PLATFORMS`` is set and names no GPU platform (``cpu``: the
    jobs do not touch the GPUs, so they need no claim); else ``CUDA_VISIBLE_DEVICES``
    when it is set (``""`` or ``-1``: none), else the indices ``nvidia-smi -L``
    lists; ``[]`` on a machine without NVIDIA GPUs.
    """
    platforms = os.environ.get("JAX_PLATFORMS", "").strip()
    if platforms and not {"cuda", "gpu"} & {p.strip().lower() for p in platforms.split(",")}:
        return []
    env = os.environ.get("CUDA_VISIBLE_DEVICES")
    if env is not None:
        ids = [x.strip() for x in env.split(",") if x.strip()]
        return [] if ids[:1] == ["-1"] else ids
    smi = shutil.which("nvidia-smi")
    if smi is None:
        return []
    try:
        out = subprocess.run([smi, "-L"], capture_output=True, text=True, timeout=30, check=True).stdout
    except (OSError, subprocess.SubprocessError):
        return []
    return [str(i) for i, line in enumerate(x for x in out.splitlines() if x.startswith("GPU "))]


def gpus_per_job() -> int:
    """``KMFJAX_GPUS_PER_JOB`` (default 1; 0: jobs are not pinned). Raises ``ValueError`` when it is not an integer >= 0."""
    raw = os.environ.get(GPUS_PER_JOB_ENV, "1")
    try:
        n = int(raw)
    except ValueError:
        n = -1
    if n < 0:
        raise ValueError(f"{GPUS_PER_JOB_ENV} must be an integer >= 0, got {raw!r}")
    return n


def jobs_at_once(without_gpus: int) -> int:
    """How many jobs of ``gpus_per_job()`` GPUs this machine runs at once; ``without_gpus`` where it has none.

    The joblib launcher's default ``n_jobs`` (``${kmfjax.jobs_at_once:2}`` in
    ``conf/hydra/launcher/joblib.yaml``).
    """
    gpus, per_job = visible_gpus(), gpus_per_job()
    if not gpus or per_job == 0:
        return int(without_gpus)
    return max(1, len(gpus) // per_job)


def _default_lock_dir() -> Path:
    return Path(tempfile.gettempdir()) / f"kmfjax-gpu-slots-{os.getuid()}"


def claim(gpus: list[str], count: int, lock_dir=None) -> list[str]:
    """Claim ``count`` of ``gpus`` (``CUDA_VISIBLE_DEVICES`` entries) that no other process holds.

    The first free ones in order; each is an exclusive ``flock`` on
    ``<lock_dir>/gpu-<id>.lock`` kept open for the life of the process. A
    process asking again gets the GPUs it holds. Raises ``RuntimeError`` when
    fewer than ``count`` are free (nothing is then held).
    """
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    lock_dir = Path(lock_dir) if lock_dir is not None else _default_lock_dir()
    key = str(lock_dir.resolve())
    if key in _held:
        return list(_held[key])
    lock_dir.mkdir(parents=True, exist_ok=True)
    got: dict[str, object] = {}
    for gpu in gpus:
        f = open(lock_dir / f"gpu-{''.join(c if c.isalnum() or c in '-_' else '_' for c in gpu)}.lock", "a+")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.close()
            continue
        f.seek(0)
        f.truncate()
        f.write(f"{os.getpid()}\n")
        f.flush()
        got[gpu] = f
        if len(got) == count:
            _held[key] = got
            return list(got)
    for f in got.values():
        f.close()  # closing releases the lock
    raise RuntimeError(
        f"{count} GPU(s) wanted, but only {len(got)} of {len(gpus)} are free: the others are held by other "
        f"kmfjax jobs on this machine (locks in {lock_dir}); run at most {len(gpus) // count} jobs at once "
        f"(hydra.launcher.n_jobs)"
    )


def pin(gpus_per_job: int = 1, lock_dir=None) -> list[str] | None:
    """Narrow ``CUDA_VISIBLE_DEVICES`` to ``gpus_per_job`` GPUs claimed for this process (:func:`claim`).

    Returns the GPUs pinned, or ``None`` where there is nothing to do (no
    GPUs, or ``gpus_per_job == 0``). A process that already holds GPUs (a
    worker reused for a later job) keeps them. Raises ``ValueError`` when the
    machine has fewer GPUs than ``gpus_per_job`` and ``RuntimeError`` when
    they are all taken (more jobs at once than GPUs).
    """
    if gpus_per_job < 0:
        raise ValueError(f"{GPUS_PER_JOB_ENV} must be >= 0, got {gpus_per_job}")
    if gpus_per_job == 0:
        return None
    lock_dir = Path(lock_dir) if lock_dir is not None else _default_lock_dir()
    held = _held.get(str(lock_dir.resolve()))
    if held is not None:
        return list(held)
    gpus = visible_gpus()
    if not gpus:
        return None
    if len(gpus) < gpus_per_job:
        raise ValueError(f"{GPUS_PER_JOB_ENV}={gpus_per_job}, but this machine has {len(gpus)} GPU(s)")
    mine = claim(gpus, gpus_per_job, lock_dir)
    os.environ["CUDA_VISIBLE_DEVICES"] = ",".join(mine)
    return mine
