"""Build hook: the bundled scenarios ship inside the package.

The scenario files are edited in the repository's top-level ``scenarios/``;
a wheel (or a non-editable ``pip install .``) copies them to
``formation/scenarios/`` so that ``formation run docking_v1`` finds them
wherever the package is installed. An editable install reads ``scenarios/``
in place (``formation.scenario.loader.SCENARIO_DIR``). Everything else about
the build is in ``pyproject.toml``.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

SCENARIOS = Path(__file__).resolve().parent / "scenarios"


class BuildPyWithScenarios(build_py):
    """``build_py`` that also copies ``scenarios/*.toml`` into ``formation/scenarios/``."""

    def run(self):
        super().run()
        if self.editable_mode:  # an editable install reads scenarios/ in place
            return
        target = Path(self.build_lib) / "formation" / "scenarios"
        target.mkdir(parents=True, exist_ok=True)
        for path in sorted(SCENARIOS.glob("*.toml")):
            shutil.copy2(path, target / path.name)


setup(cmdclass={"build_py": BuildPyWithScenarios})
