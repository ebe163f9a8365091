"""Reading YAML with errors a user can act on (the file and line, never a traceback).

Every YAML the project reads (run configs, ``--set`` values, robot descriptions) goes through
:func:`load_yaml`, whose floats are YAML 1.2's: PyYAML implements YAML 1.1, which reads ``1e-3``,
``12e-3`` or ``1E3`` (no dot, or no exponent sign) as strings; here they are numbers, as in YAML 1.2
and JSON. Everything else is PyYAML's safe loader unchanged.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from nasrem.errors import ConfigError


class NumberLoader(yaml.SafeLoader):
    """The safe loader plus YAML 1.2's floats without a dot or without an exponent sign, and refusing a
    key given twice in one mapping (YAML 1.2 requires keys to be unique; PyYAML keeps the last)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} given twice (lines {seen[key] + 1} and {key_node.start_mark.line + 1})",
                    key_node.start_mark,
                )  # fmt: skip
            seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)


#: The scientific forms YAML 1.1 leaves as strings: 1e-3, 12e-3, 1E3, 1.5e3, .5e2, -2e+1.
_FLOAT_1_2 = re.compile(r"^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$")  # YAML 1.2 core schema
NumberLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_1_2, list("-+.0123456789"))


def load_yaml(text: str) -> Any:
    """The parsed content of YAML text (YAML 1.2 floats); raises :class:`yaml.YAMLError`."""
    return yaml.load(text, Loader=NumberLoader)  # a SafeLoader subclass: safe


def read_yaml(path: Path) -> Any:
    """The parsed content of a YAML file; :class:`ConfigError` naming the file and line on a syntax error."""
    if path.is_dir():
        raise ConfigError("", "is a directory, not a YAML file", str(path))
    try:
        return load_yaml(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError("", f"not a text file (UTF-8 cannot decode byte {exc.start})", str(path)) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError("", f"YAML syntax error{where}: {getattr(exc, 'problem', exc)}", str(path)) from None
