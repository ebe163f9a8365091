"""Reading YAML files with errors a user can act on (the file and line, never a traceback)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from nasrem.errors import ConfigError


def read_yaml(path: Path) -> Any:
    """The parsed content of a YAML file; :class:`ConfigError` naming the file and line on a syntax error."""
    try:
        return yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError("", f"YAML syntax error{where}: {getattr(exc, 'problem', exc)}", str(path)) from None
