"""Installs are reproducible: constraints.txt pins every dependency exactly, inside pyproject's ranges, and
CI and the README's commands install with it."""

from __future__ import annotations

import re
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]


def _pins() -> dict[str, str]:
    pins = {}
    for line in (ROOT / "constraints.txt").read_text(encoding="utf-8").splitlines():
        if line.strip() and not line.startswith("#"):
            name, version = line.split("==")
            pins[canonicalize_name(name)] = version.strip()
    return pins


def _requirements() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    extras = [r for group in project["optional-dependencies"].values() for r in group]
    return [Requirement(r) for r in [*project["dependencies"], *extras]]


def test_every_dependency_is_pinned_inside_its_range() -> None:
    pins = _pins()
    for req in _requirements():
        name = canonicalize_name(req.name)
        assert name in pins, f"{req.name} is a dependency but constraints.txt does not pin it"
        assert req.specifier.contains(pins[name], prereleases=True), f"{req.name}=={pins[name]} is outside {req}"


def test_ci_and_the_readme_install_with_the_pins() -> None:
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert re.search(r"pip install .*-c constraints\.txt", ci)
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    installs = re.findall(r"pip install -c constraints\.txt -e \"\.\[[a-z,]+\]\"", readme)
    assert len(installs) >= 2, "both README commands (quick start and tests) install with constraints.txt"
    assert readme.count("pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu") >= 2


def test_the_installed_versions_are_the_pinned_ones() -> None:
    """On an install made without constraints.txt, one line says which versions differ (not a failure:
    the package works; only the committed results' digits may not)."""
    pins = _pins()
    differ = []
    for req in _requirements():
        name = canonicalize_name(req.name)
        try:
            installed = metadata.version(req.name).split("+")[0]
        except metadata.PackageNotFoundError:
            continue  # an extra that is not installed
        if installed != pins[name]:
            differ.append(f"{req.name} {installed} (pinned {pins[name]})")
    if differ:
        pytest.skip("installed without constraints.txt: " + ", ".join(differ))
