import os
import tempfile

# The fake-autopilot fixtures also come through the package's pytest11 entry point; listing them
# keeps a run from a checkout that is not installed working (same name: registered once).
pytest_plugins = ["sitl_fixtures.pytest_plugin"]

# Journals a test does not place go to the state dir (bridge.paths): keep them out of $HOME.
os.environ.setdefault("XDG_STATE_HOME", tempfile.mkdtemp(prefix="gaze-inspect-test-state-"))
