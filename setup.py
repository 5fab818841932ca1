"""Package discovery for the customer's layout.

``framework/`` installs as ``mgmpc``, ``plugins/`` as ``mgmpc.plugins`` and ``proofs/`` as
``mgmpc.proofs`` (``package-dir`` in pyproject.toml). Sub-packages are discovered here so that a
new plugin folder needs no edit of the packaging metadata.
"""

from setuptools import find_packages, setup

ROOTS = {"mgmpc": "framework", "mgmpc.plugins": "plugins", "mgmpc.proofs": "proofs"}

packages = []
for name, folder in ROOTS.items():
    packages.append(name)
    packages.extend(f"{name}.{sub}" for sub in find_packages(folder))

setup(packages=packages, package_dir=ROOTS)
