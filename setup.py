"""Package layout only; everything else is in setup.cfg.

The click commands live in the top-level folder ``cli/`` and ship as the subpackage
``ovrecon.cli``, so no top-level package named ``cli`` lands in site-packages.
"""

from setuptools import find_packages, setup

setup(
    packages=find_packages(include=["ovrecon", "ovrecon.*"]) + ["ovrecon.cli"],
    package_dir={"ovrecon": "ovrecon", "ovrecon.cli": "cli"},
)
