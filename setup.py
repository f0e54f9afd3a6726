"""Maps the repository's top-level folders onto the ``mp3rl`` namespace.

``envs/`` becomes ``mp3rl.envs``, ``envs/primitives/`` becomes ``mp3rl.envs.primitives`` and so on, so that a new
subfolder needs no edit here. ``sweeps/`` (data only: the shipped sweep files) becomes the package-data folder
``mp3rl.sweeps``, read through ``importlib.resources`` (``mp3rl.platform.cli.shipped_sweep``), so that a
non-editable install (``pip install .``) carries them. Metadata lives in pyproject.toml.
"""

from pathlib import Path

from setuptools import setup

ROOTS = ("envs", "algorithms", "platform", "analysis", "sweeps")
DATA_SUFFIXES = ("*.xml", "*.stl", "*.obj", "*.png", "*.json", "*.yaml", "*.html", "*.css")
here = Path(__file__).parent

packages: list[str] = []
package_dir: dict[str, str] = {}
for root in ROOTS:
    packages.append(f"mp3rl.{root}")
    package_dir[f"mp3rl.{root}"] = root
    for sub in sorted((here / root).rglob("*")):
        if sub.is_dir() and "__pycache__" not in sub.parts and not sub.name.startswith("."):
            rel = sub.relative_to(here / root)
            packages.append("mp3rl." + root + "." + ".".join(rel.parts))

setup(
    packages=packages,
    package_dir=package_dir,
    package_data={pkg: list(DATA_SUFFIXES) for pkg in packages},
    include_package_data=True,
)
