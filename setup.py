"""What pyproject.toml cannot say: ``configs/`` stays at the top of the repository and ships inside
the package as ``torchrl_impper/configs``, where an installed ``impper-train`` finds it
(``torchrl_impper/train.py``: ``CONFIG_DIR``). Everything else is in pyproject.toml."""

from setuptools import find_packages, setup

setup(
    packages=[*find_packages(include=["torchrl_impper", "torchrl_impper.*"]), "torchrl_impper.configs"],
    package_dir={"torchrl_impper.configs": "configs"},
    package_data={"torchrl_impper": ["py.typed", "__init__.pyi"], "torchrl_impper.configs": ["**/*.yaml"]},
)
