"""Test-session settings.

The shipped tracker (``humanx_jax/assets/tracker``) turns physics on by default in ``humanx
react``, ``serve``, ``demo`` and ``eval``. Tests of those commands' kinematic paths must not
depend on whether a tracker ships, so the session sets ``HUMANX_TRACKER=none`` (inherited by the
subprocesses the tests start); tests of physics pass ``--tracker`` / a tracker explicitly, and
``tests/test_shipped_tracker.py`` removes the variable to test the shipped default itself.

Many tests build the same tiny models (the MJX humanoid, the tracking env, the tiny planner) and
so compile the same XLA programs again. The session shares one persistent JAX compilation cache:
a fresh temporary folder made by the pytest process that starts the session, handed through the
environment to the xdist workers and to the subprocesses tests start, and deleted at the end. It
starts empty, so every program is still compiled once per session. Set
``JAX_COMPILATION_CACHE_DIR`` yourself to keep a cache between sessions.

The suite is compile-bound on the CPU, so it compiles with quicker XLA settings, put in
``XLA_FLAGS`` (and so inherited by the workers and the subprocesses tests start): backend
optimisation level 1 and the CPU loop emitters instead of the fusion emitters (the physics
interaction rollout compiles in 38.8 s instead of 50.8 s). ``HUMANX_TEST_XLA_FLAGS_OPT0`` holds
the same flags at level 0 (26.5 s) for the subprocess tests that set it (the big CLI runs).
Level 0 is not the whole suite's: on this jaxlib it gives NaN gradients of the evaluator's strided
convolutions and breaks the live/batch physics equivalence (benchmarks/NOTES.md, "Test suite time
(session 19)"). ``HUMANX_TEST_FAST_COMPILE=0`` keeps XLA's defaults.
"""

import os
import shutil
import tempfile

os.environ["HUMANX_TRACKER"] = "none"

_FAST = ("--xla_backend_optimization_level", "--xla_cpu_use_fusion_emitters")


def _xla_flags(level: int) -> str:
    """XLA_FLAGS without any setting of _FAST, plus the quick-compile ones at ``level``."""
    keep = [f for f in os.environ.get("XLA_FLAGS", "").split() if not f.startswith(_FAST)]
    return " ".join(keep + [f"{_FAST[0]}={level}", f"{_FAST[1]}=false"])


if os.environ.get("HUMANX_TEST_FAST_COMPILE", "1") != "0":
    os.environ["HUMANX_TEST_XLA_FLAGS_OPT0"] = _xla_flags(0)
    os.environ["XLA_FLAGS"] = _xla_flags(1)
else:
    os.environ.setdefault("HUMANX_TEST_XLA_FLAGS_OPT0", os.environ.get("XLA_FLAGS", ""))

_OWN_CACHE = "JAX_COMPILATION_CACHE_DIR" not in os.environ
if _OWN_CACHE:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="humanx-test-xla-")


def pytest_unconfigure(config):
    # only the process that made the folder removes it (xdist workers inherit the variable)
    if _OWN_CACHE and not hasattr(config, "workerinput"):
        shutil.rmtree(os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)
