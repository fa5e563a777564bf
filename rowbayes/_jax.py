"""Global JAX settings of a rowbayes process: float64 and the persistent compilation cache.

Made by the CLI entry and by the workers of a design study (a process or Dask worker runs the
same settings as the CLI), never at import time; tests/conftest.py sets float64 itself.
"""

from __future__ import annotations

import os
import stat
import sys

__all__ = [
    "configure_jax",
    "compilation_cache_dir",
    "unsafe_cache",
    "STUDY_HOST_DEVICES",
]

#: Host devices of a design study's processes (``rowbayes design`` and its workers) on any
#: machine: a study runs a chain per device, and its draws differ in the last bits with the
#: number of devices (measured; the chains then amplify it); with the same count everywhere a
#: study gives the same files in-process, in local processes and on a cluster.
STUDY_HOST_DEVICES = 4


def configure_jax(host_devices: int | None = None) -> None:
    """Global JAX/NumPyro settings (float64, host devices, compile cache), made by the CLI entry
    and a study's workers only (never at import)."""
    # at least 4 host devices so 4 NUTS chains run in parallel even on 2 cores
    n = host_devices or min(max(os.cpu_count() or 1, 4), 8)
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()
    import jax

    jax.config.update("jax_enable_x64", True)
    cache = compilation_cache_dir()
    if cache is not None and "JAX_COMPILATION_CACHE_DIR" not in os.environ:
        try:
            os.makedirs(cache, mode=0o700, exist_ok=True)
        except OSError:  # no writable cache folder: compile every time, as without one
            return
        problem = unsafe_cache(cache)
        if problem:
            print(
                f"rowbayes: warning: compile cache {cache} {problem}, so it is not used "
                "(compiled code others can write is code they can run as you); "
                "fix: chmod go-w it, or set ROWBAYES_COMPILE_CACHE to a folder of your own "
                "or to off",
                file=sys.stderr,
            )
            return
        _configure_compile_cache(cache)


# Bounded, which also makes JAX lock the folder (filelock) while it reads or writes an entry:
# unlocked, a process could read another's half-written program (a design study's workers, two
# fits at once) and warn that the entry is broken
CACHE_MAX_BYTES = 2 * 1024**3


def _configure_compile_cache(folder: str) -> None:
    """Point JAX's persistent compilation cache at ``folder`` (global settings; see above)."""
    import jax

    jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update("jax_compilation_cache_max_size", CACHE_MAX_BYTES)
    # keep the small programs too (JAX's default keeps only those that took >= 1 s to
    # compile): a fit's prior draws and kinematics are dozens of them, ≈ 3 s in all
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


def compilation_cache_dir() -> str | None:
    """Folder where compiled XLA programs persist between runs (JAX's persistent compilation
    cache; a rerun of the same fit skips the ~10 s compilation of its sampler):
    ``$ROWBAYES_COMPILE_CACHE`` (a folder, or ``off``), else ``$XDG_CACHE_HOME/rowbayes/jax``
    or ``~/.cache/rowbayes/jax``. The cache holds executable code: keep it private."""
    value = os.environ.get("ROWBAYES_COMPILE_CACHE", "").strip()
    if value.lower() in ("off", "0", "no", "false", "none"):
        return None
    if value:
        return os.path.expanduser(value)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "rowbayes", "jax")


def unsafe_cache(folder: str) -> str | None:
    """Why the compile-cache ``folder`` must not be used (None when it is safe): it must be
    a folder of this user's that no one else can write to."""
    try:
        st = os.stat(folder)
    except OSError as exc:
        return f"cannot be read ({exc.strerror})"
    if not stat.S_ISDIR(st.st_mode):
        return "is not a folder"
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        return f"belongs to another user (uid {st.st_uid})"
    if st.st_mode & 0o022:
        return f"can be written by others (mode {stat.filemode(st.st_mode)})"
    return None
