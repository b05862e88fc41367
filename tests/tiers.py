"""The isolated test tiers (``tests/conftest.py``, ``tests/test_isolated_tiers.py``):
which process this is, and the files each tier runs."""

import os

#: "" in the main run; "torch" or "ray" in an isolated tier's child pytest.
ISOLATED = os.environ.get("FORMATION_TEST_ISOLATED", "")
#: Files that import torch at collection (never collected in the main run).
TORCH_FILES = ("env/test_sb3.py", "env/test_sb3_vec.py", "env/test_torchrl.py")
#: Files holding tests marked ``ray`` (those run only in the ray tier).
RAY_FILES = ("sweep/test_sweep.py", "cli/test_cli_errors.py")
#: Marked tiers: marker -> its files.
MARKED_TIERS = {"ray": RAY_FILES}
