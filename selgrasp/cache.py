"""What selgrasp keeps between runs, all under one directory: the grippers' signed-distance grids and JAX's
compiled programs (so that a second ``selgrasp plan`` process does not compile again).

``cache_dir()``: ``$SELGRASP_CACHE_DIR``, else ``$XDG_CACHE_HOME/selgrasp``, else ``~/.cache/selgrasp``.
Importing selgrasp turns JAX's persistent compilation cache on there (``jax/``; every compile kept, none too
small or too quick; at most ``JAX_CACHE_BYTES``, least recently used dropped first), unless
``SELGRASP_JAX_CACHE=0`` or the program already chose a JAX cache directory of its own. Warp keeps its kernel
cache under its own directory (``warp.config.kernel_cache_dir``), across processes, without our help.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

JAX_CACHE_BYTES = 2 * 1024**3


def cache_dir() -> Path:
    """``$SELGRASP_CACHE_DIR``, else ``$XDG_CACHE_HOME/selgrasp``, else ``~/.cache/selgrasp``."""
    if os.environ.get("SELGRASP_CACHE_DIR"):
        return Path(os.environ["SELGRASP_CACHE_DIR"])
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "selgrasp"


def enable_jax_cache() -> Path | None:
    """Turn JAX's persistent compilation cache on under ``cache_dir() / "jax"`` (see the module docstring).
    Returns the directory JAX caches in, or None when ``SELGRASP_JAX_CACHE=0``. Before JAX is imported this
    only sets its environment variables (JAX reads them on import), so it costs nothing."""
    if os.environ.get("SELGRASP_JAX_CACHE", "1").strip().lower() in ("0", "false", "no", "off"):
        return None
    settings = {"jax_compilation_cache_dir": str(cache_dir() / "jax"),
                "jax_persistent_cache_min_compile_time_secs": 0,
                "jax_persistent_cache_min_entry_size_bytes": 0,
                "jax_compilation_cache_max_size": JAX_CACHE_BYTES}
    if "jax" not in sys.modules:
        for name, value in settings.items():
            os.environ.setdefault(name.upper(), str(value))  # the program's own choice wins
        return Path(os.environ["JAX_COMPILATION_CACHE_DIR"])
    import jax

    if jax.config.jax_compilation_cache_dir:  # imported first, with a cache of its own
        return Path(jax.config.jax_compilation_cache_dir)
    for name, value in settings.items():
        jax.config.update(name, value)
    return Path(settings["jax_compilation_cache_dir"])
