"""Reading the YAML files of the package (shipped in ``hydro_daq/config``) and of the user."""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

import yaml

__all__ = ["read_yaml", "read_shipped_yaml", "shipped_config_path"]


def shipped_config_path(name: str) -> str:
    """File system path of ``hydro_daq/config/<name>`` (for node parameters and the README)."""
    return str(resources.files("hydro_daq") / "config" / name)


def _parse(text: str, source: str, error: type[Exception]) -> Any:
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise error(f"{source!r} is not valid YAML: {str(err).splitlines()[0]}") from None


def read_yaml(path: str | Path, error: type[Exception]) -> tuple[Any, str]:
    """The parsed YAML of ``path`` and its name for messages; failures raise ``error``."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as err:
        raise error(f"cannot read {source!r}: {err.strerror}") from None
    return _parse(text, source, error), source


def read_shipped_yaml(name: str, error: type[Exception]) -> tuple[Any, str]:
    """The parsed YAML of the shipped ``hydro_daq/config/<name>``."""
    source = f"hydro_daq/config/{name}"
    text = (resources.files("hydro_daq") / "config" / name).read_text(encoding="utf-8")
    return _parse(text, source, error), source
