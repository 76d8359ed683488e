"""The one packaging rule pyproject.toml cannot state: the Hydra configs in the top-level ``conf/`` ship in
the wheel as the package data ``torchrl_ere/conf``. ``[tool.setuptools.packages.find]`` names a package after
its folder, so the package ``torchrl_ere.conf`` that maps onto ``conf/`` is added here to what it would find
(namespace packages included, as its default); every other field is pyproject.toml's."""

from setuptools import find_namespace_packages, setup

setup(
    packages=find_namespace_packages(include=["torchrl_ere", "torchrl_ere.*"]) + ["torchrl_ere.conf"],
    package_dir={"torchrl_ere.conf": "conf"},
    package_data={"torchrl_ere.conf": ["**/*.yaml"]},
)
