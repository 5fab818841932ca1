"""Package discovery for the customer's layout.

``framework/`` installs as ``mgmpc``, ``plugins/`` as ``mgmpc.plugins`` and ``proofs/`` as
``mgmpc.proofs`` (``package-dir`` in pyproject.toml); ``examples/`` ships as ``mgmpc.examples`` with
its problem files, so ``mgmpc run robot`` works in any installation. Sub-packages are discovered here so that a
new plugin folder needs no edit of the packaging metadata.
"""

from setuptools import find_packages, setup

ROOTS = {"mgmpc": "framework", "mgmpc.plugins": "plugins", "mgmpc.proofs": "proofs",
         "mgmpc.examples": "examples"}

packages = []
for name, folder in ROOTS.items():
    packages.append(name)
    packages.extend(f"{name}.{sub}" for sub in find_packages(folder))

setup(packages=packages, package_dir=ROOTS,
      package_data={"mgmpc.examples": ["*.toml", "broken/*.toml"]})
