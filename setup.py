"""The build step of the wheel (the rest of the metadata is pyproject.toml).

1. The shipped missions and vehicles: the top-level ``missions/*.yaml`` and
   ``configs/vehicles/*.yaml`` (the one copy of each file, where the project keeps them)
   are copied into the wheel as ``gameflight/shipped/missions/`` and
   ``gameflight/shipped/configs/vehicles/``, the same layout, so a mission's
   ``vehicle: ../configs/vehicles/quad_690g.yaml`` resolves in the installed package
   too (gameflight/config/shipped.py finds them; an editable install reads the tree).
   The shipped campaigns (``campaigns/*.yaml``, whose missions are ``../missions/...``) go to
   ``gameflight/shipped/campaigns/`` the same way.
2. The build tree (``build/lib``, ``build/bdist.*``) and the metadata folder
   (``gameflight.egg-info``) live in temporary folders removed at the end, so ``pip install .``
   leaves neither ``build/`` nor ``gameflight.egg-info/`` in the checkout.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from pathlib import Path

from setuptools import setup
from setuptools.command.build import build
from setuptools.command.build_py import build_py
from setuptools.command.egg_info import egg_info

HERE = Path(__file__).resolve().parent
#: source folder (relative to the checkout) -> the same path under gameflight/shipped/ in the wheel
SHIPPED = ("missions", "configs/vehicles", "campaigns")


class BuildInTemp(build):
    """``build`` with its ``build_base`` in a temporary folder (removed when the build process ends)."""

    def initialize_options(self):
        super().initialize_options()
        self.build_base = tempfile.mkdtemp(prefix="gameflight-build-")
        atexit.register(shutil.rmtree, self.build_base, True)


class EggInfoInTemp(egg_info):
    """``egg_info`` writing ``gameflight.egg-info`` into a temporary folder unless a caller names one (pip's
    metadata step and ``editable_wheel`` do)."""

    def initialize_options(self):
        super().initialize_options()
        self.egg_base = tempfile.mkdtemp(prefix="gameflight-egg-")
        atexit.register(shutil.rmtree, self.egg_base, True)


class BuildPyWithShipped(build_py):
    """``build_py`` that also copies the shipped missions and vehicles into the package."""

    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):  # an editable install reads the source tree itself
            return
        for sub in SHIPPED:
            target = Path(self.build_lib) / "gameflight" / "shipped" / sub
            target.mkdir(parents=True, exist_ok=True)
            for src in sorted((HERE / sub).glob("*.yaml")):
                self.copy_file(str(src), str(target / src.name))


setup(cmdclass={"build": BuildInTemp, "build_py": BuildPyWithShipped, "egg_info": EggInfoInTemp})
