"""Test-session settings.

The shipped tracker (``humanx_jax/assets/tracker``) turns physics on by default in ``humanx
react``, ``serve``, ``demo`` and ``eval``. Tests of those commands' kinematic paths must not
depend on whether a tracker ships, so the session sets ``HUMANX_TRACKER=none`` (inherited by the
subprocesses the tests start); tests of physics pass ``--tracker`` / a tracker explicitly, and
``tests/test_shipped_tracker.py`` removes the variable to test the shipped default itself.
"""

import os

os.environ["HUMANX_TRACKER"] = "none"
