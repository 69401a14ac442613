"""Strict reading of the YAML files people write (run configs, skeleton maps): UTF-8, no NUL,
no repeated key, not nested without end; errors name the file and line."""

from __future__ import annotations

import typing
from pathlib import Path

import yaml

from splinemotion.errors import UserError


class _UniqueKeyLoader(yaml.SafeLoader):
    """YAML's safe loader, refusing a mapping that repeats a key (YAML says keys are unique;
    PyYAML would keep the last one silently)."""

    def construct_mapping(self, node, deep=False):
        seen: set = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            if isinstance(key, typing.Hashable) and key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


def read_yaml(path: str | Path, what: str) -> object:
    """The content of the YAML file ``path`` (a ``what``: "config", "skeleton map")."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise UserError(f"{path}: cannot read {what} ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        number = raw[:exc.start].count(b"\n") + 1
        raise UserError(f"{path}:{number}: not UTF-8 text (byte {exc.start}); save the {what} "
                        "as UTF-8") from None
    if "\0" in text:
        raise UserError(f"{path}: holds a NUL character; not a YAML text file")
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)
    except RecursionError:
        raise UserError(f"{path}: nested too deeply to be a {what}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        raise UserError(f"{path}{line}: not valid YAML ({getattr(exc, 'problem', exc)})") \
            from None
