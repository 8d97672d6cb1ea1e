"""Checking a parsed JSON document against one of the contract's schema files (jsonschema, draft 2020-12),
each problem one line naming the source and the JSON path: `manifest.json: stimuli[3].sha256: must be ...`.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable, Iterable
from importlib import resources
from typing import Any

from jsonschema import Draft202012Validator
from jsonschema.exceptions import ValidationError

# JSON Schema's type names as the messages say them (the names a Python reader of the JSON sees)
TYPE_NAMES = {
    "integer": "int",
    "number": "int or float",
    "string": "str",
    "object": "object",
    "array": "list",
    "boolean": "bool",
    "null": "null",
}
_REPR_MAX_CHARS = 80


class ContractError(ValueError):
    """A document that breaks its contract; `problems` holds one line per problem, each naming the field."""

    def __init__(self, problems: list[str]) -> None:
        super().__init__("\n".join(problems))
        self.problems = list(problems)


@functools.cache
def load_schema(name: str) -> dict[str, Any]:
    """A schema file of this package (e.g. "manifest.schema.json"), parsed."""
    return json.loads(resources.files("contracts").joinpath(name).read_text(encoding="utf-8"))


@functools.cache
def validator(name: str) -> Draft202012Validator:
    schema = load_schema(name)
    Draft202012Validator.check_schema(schema)  # a broken schema file is a bug here, not bad input
    return Draft202012Validator(schema)


def json_path(parts: Iterable[str | int]) -> str:
    """`stimuli[3].sha256` from ("stimuli", 3, "sha256"); the empty path is the document itself: `<top>`."""
    out = ""
    for part in parts:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "<top>"


def short_repr(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= _REPR_MAX_CHARS else text[: _REPR_MAX_CHARS - 3] + "..."


def got(value: Any) -> str:
    """`str '60'`: what was found, with its type, for "expected ..." messages."""
    kind = "null" if value is None else type(value).__name__
    return kind if value is None else f"{kind} {short_repr(value)}"


def _message(error: ValidationError, name: Callable[[list[str | int]], str]) -> list[tuple[str, str]]:
    """(where, message) pairs for one jsonschema error, in the words docs/manifest.md uses."""
    path, value, rule, arg = list(error.absolute_path), error.instance, error.validator, error.validator_value
    where = name(path)
    expected = error.schema.get("x-expected") if isinstance(error.schema, dict) else None
    if rule == "required":
        return [(name([*path, key]), "is missing") for key in arg if key not in value]
    if rule == "additionalProperties":
        known = sorted(error.schema.get("properties", {}))
        unknown = sorted(set(value) - set(known))
        return [(where, f"unknown key(s) {unknown} (this schema has {known})")]
    if rule == "type":
        kinds = [arg] if isinstance(arg, str) else list(arg)
        if expected:
            return [(where, f"expected {expected}, got {got(value)}")]
        return [(where, f"expected {' or '.join(TYPE_NAMES.get(k, k) for k in kinds)}, got {got(value)}")]
    if rule == "const":
        return [(where, f"must be {arg!r}, got {short_repr(value)}")]
    if rule == "enum":
        return [(where, f"must be one of {list(arg)}, got {short_repr(value)}")]
    if rule in ("pattern", "maxLength", "minLength") and expected:
        detail = f" ({len(value)} characters)" if rule == "maxLength" else ""
        return [(where, f"must be {expected}{detail}, got {short_repr(value)}")]
    if rule == "minLength":
        return [(where, "must not be empty" if arg == 1 else f"must hold at least {arg} characters")]
    bounds = {"minimum": ">=", "exclusiveMinimum": ">", "maximum": "<=", "exclusiveMaximum": "<"}
    if rule in bounds:
        return [(where, f"must be {bounds[rule]} {arg}, got {short_repr(value)}")]
    if rule == "minItems":
        return [(where, f"must hold at least {arg} item(s), got {len(value)}")]
    if rule == "maxItems":
        return [(where, f"must hold at most {arg} item(s), got {len(value)}")]
    if rule == "uniqueItems":
        twice = sorted({short_repr(v) for i, v in enumerate(value) if v in value[:i]})
        return [(where, f"lists {', '.join(twice)} more than once")]
    return [(where, error.message)]


def _sort_key(error: ValidationError) -> tuple:
    # list indices numerically, keys alphabetically, so that problems read in document order
    return tuple((0, p, "") if isinstance(p, int) else (1, 0, p) for p in error.absolute_path)


def schema_problems(
    document: Any,
    schema_name: str,
    *,
    source: str,
    name: Callable[[list[str | int]], str] = json_path,
) -> list[str]:
    """Every way `document` breaks the schema file `schema_name`, one line each: `SOURCE: WHERE: message`,
    WHERE being `name(path)` (default: the JSON path)."""
    errors = sorted(validator(schema_name).iter_errors(document), key=_sort_key)
    problems: list[str] = []
    for error in errors:
        for where, message in _message(error, name):
            line = f"{source}: {where}: {message}"
            if line not in problems:
                problems.append(line)
    return problems
