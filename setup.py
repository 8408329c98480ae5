"""The build's one step beyond pyproject.toml: the web client's three.js and iwer files, copied
from node_modules (npm ci) into the viz bridge's vendor/ folder of the build, so an installed
copy serves the headset page without a checkout (services/viz_bridge/vendor.py says which)."""

import importlib.util
import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
VIZ = Path("services", "viz_bridge")


def _vendor_module():
    # By its path: the package's dependencies are not installed while it builds.
    spec = importlib.util.spec_from_file_location("sc_rig_vendor", HERE / VIZ / "vendor.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class BuildWithVendor(build_py):
    def run(self):
        super().run()
        if self.editable_mode:  # an editable install runs in the checkout: node_modules is there
            return
        node_modules = HERE / "node_modules"
        for rel in _vendor_module().needed_files(node_modules, HERE / VIZ / "web"):
            target = Path(self.build_lib, VIZ, "vendor", rel)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(node_modules / rel, target)


setup(cmdclass={"build_py": BuildWithVendor})
