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
"""

import os
import shutil
import tempfile

os.environ["HUMANX_TRACKER"] = "none"

_OWN_CACHE = "JAX_COMPILATION_CACHE_DIR" not in os.environ
if _OWN_CACHE:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="humanx-test-xla-")


def pytest_unconfigure(config):
    # only the process that made the folder removes it (xdist workers inherit the variable)
    if _OWN_CACHE and not hasattr(config, "workerinput"):
        shutil.rmtree(os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)
