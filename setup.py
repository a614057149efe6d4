"""Maps the design card's top-level folders onto one import name, ``trenchbot``.

``core/`` installs as ``trenchbot.core``, ``plugins/`` as ``trenchbot.plugins`` and so on; every
sub-package below them is found automatically. All other metadata lives in pyproject.toml.
"""

from setuptools import find_packages, setup

TOP_LEVEL = ("core", "plugins", "sim", "evaluation", "profiles")

package_dir = {"trenchbot": "src_trenchbot"}
for top in TOP_LEVEL:
    for sub in [top, *(f"{top}.{name}" for name in find_packages(top))]:
        package_dir[f"trenchbot.{sub}"] = sub.replace(".", "/")

setup(packages=sorted(package_dir), package_dir=package_dir)
