"""The JSON Schema of ``gvdn.schedule/1``, shipped as package data and copied into every plan folder."""

from importlib import resources

from gvdn_lab.executor import SCHEMA_FILE


def schema_text() -> str:
    """The shipped JSON Schema (draft 2020-12) of ``gvdn.schedule/1``."""
    return resources.files("sim2real.schemas").joinpath(SCHEMA_FILE).read_text(encoding="utf-8")
