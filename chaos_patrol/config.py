"""Strict configuration sections: frozen dataclasses with named, ranged fields.

Every tunable of the package is a field of a frozen dataclass declared with :func:`param`,
which records its description and allowed range. The same metadata drives

* :func:`build` -- a loader that rejects unknown keys and bad values by name, used by the
  headless tools and the tests;
* the ROS adapters in :mod:`chaos_patrol.nodes.params`, which declare one ROS parameter per
  field with a descriptor and check runtime changes with :func:`check`.

This module imports only the standard library and numpy.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from typing import Any, Mapping, Sequence, Type, TypeVar

T = TypeVar('T')


class ConfigError(ValueError):
    """A configuration value is missing, unknown or outside its allowed range."""


def param(default: Any, description: str, *, low: float | None = None,
          high: float | None = None, choices: Sequence[Any] | None = None,
          read_only: bool = False, kind: type | None = None) -> Any:
    """Declare a configuration field with its description and allowed range.

    Parameters
    ----------
    default
        Default value; its type (bool, int, float, str, or a list of one of them) is the
        field's type.
    description
        One line for users: what the value means and its unit.
    low, high
        Inclusive numeric bounds (for lists: bounds of every element).
    choices
        Allowed values, for strings.
    read_only
        The value may only be set at start-up, not changed at runtime.
    kind
        Element type of a list field whose default is empty.
    """
    meta = {'description': description, 'low': low, 'high': high,
            'choices': tuple(choices) if choices is not None else None,
            'read_only': read_only, 'kind': kind}
    if isinstance(default, (list, tuple)):
        frozen = tuple(default)
        return dataclasses.field(default_factory=lambda: frozen, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _kind(f: dataclasses.Field) -> type:
    """Return the scalar type of a field (float, int, bool, str) and whether it is a list."""
    default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
    if isinstance(default, tuple):
        if f.metadata.get('kind') is not None:
            return f.metadata['kind']
        if not default:
            raise TypeError(f'field {f.name} needs a non-empty default list or a kind')
        return type(default[0])
    return type(default)


def is_list_field(f: dataclasses.Field) -> bool:
    """Return True if the field holds a list of values."""
    default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
    return isinstance(default, tuple)


def field_kind(f: dataclasses.Field) -> type:
    """Return the scalar Python type of a field (bool, int, float or str)."""
    return _kind(f)


def _coerce_scalar(section: str, name: str, kind: type, value: Any) -> Any:
    where = f'{section}.{name}' if section else name
    if kind is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f'{where}: expected true or false, got {value!r}')
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f'{where}: expected an integer, got {value!r}')
        return int(value)
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f'{where}: expected a number, got {value!r}')
        value = float(value)
        if math.isnan(value):
            raise ConfigError(f'{where}: expected a number, got NaN')
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f'{where}: expected a string, got {value!r}')
        return value
    raise TypeError(f'unsupported field type {kind} for {where}')


def _check_range(section: str, f: dataclasses.Field, value: Any) -> None:
    where = f'{section}.{f.name}' if section else f.name
    meta = f.metadata
    low, high, choices = meta.get('low'), meta.get('high'), meta.get('choices')
    values = value if isinstance(value, tuple) else (value,)
    for v in values:
        if choices is not None and v not in choices:
            raise ConfigError(f'{where}: {v!r} is not one of {list(choices)}')
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            if (low is not None and v < low) or (high is not None and v > high):
                raise ConfigError(f'{where}: {v!r} is outside the allowed range '
                                  f'[{_fmt(low)}, {_fmt(high)}]')


def _fmt(bound: float | None) -> str:
    return '-inf' if bound is None else repr(bound)


def coerce(section: str, f: dataclasses.Field, value: Any) -> Any:
    """Convert one raw value to the field's type and check its range; raise ConfigError."""
    kind = _kind(f)
    where = f'{section}.{f.name}' if section else f.name
    if is_list_field(f):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f'{where}: expected a list, got {value!r}')
        out = tuple(_coerce_scalar(section, f'{f.name}[{i}]', kind, v)
                    for i, v in enumerate(value))
    else:
        out = _coerce_scalar(section, f.name, kind, value)
    _check_range(section, f, out)
    return out


def build(cls: Type[T], mapping: Mapping[str, Any] | None, section: str = '') -> T:
    """Build a config dataclass from a mapping, rejecting unknown keys and bad values.

    Nested dataclass fields (declared with ``dataclasses.field(default_factory=Sub)``) are
    built recursively from nested mappings.

    Raises
    ------
    ConfigError
        Naming the key (``section.key``), the value and what was expected.
    """
    mapping = dict(mapping or {})
    if not isinstance(mapping, dict):
        raise ConfigError(f'{section or "config"}: expected a mapping, got {mapping!r}')
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(mapping) - set(fields))
    if unknown:
        where = f'{section}: ' if section else ''
        raise ConfigError(f'{where}unknown key(s) {unknown}; allowed: {sorted(fields)}')
    kwargs = {}
    for name, value in mapping.items():
        f = fields[name]
        sub = _nested_type(f)
        child = f'{section}.{name}' if section else name
        if sub is not None:
            if not isinstance(value, Mapping):
                raise ConfigError(f'{child}: expected a mapping, got {value!r}')
            kwargs[name] = build(sub, value, child)
        else:
            kwargs[name] = coerce(section, f, value)
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        if section and not str(exc).startswith(section):
            raise ConfigError(f'{section}.{exc}') from None
        raise


def _nested_type(f: dataclasses.Field) -> type | None:
    if f.default_factory is not dataclasses.MISSING and dataclasses.is_dataclass(
            f.default_factory):
        return f.default_factory
    return None


def check(config: T, name: str, value: Any) -> T:
    """Return a copy of ``config`` with field ``name`` set to ``value``, or raise ConfigError.

    This is the pure check that the ROS on-set-parameters callback calls.
    """
    fields = {f.name: f for f in dataclasses.fields(config)}
    if name not in fields:
        raise ConfigError(f'unknown parameter {name!r}')
    new = coerce('', fields[name], value)
    return dataclasses.replace(config, **{name: new})


def to_dict(config: Any) -> dict[str, Any]:
    """Return a plain (YAML-friendly) dict of a config dataclass, lists as lists."""
    out = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value):
            out[f.name] = to_dict(value)
        elif isinstance(value, tuple):
            out[f.name] = list(value)
        else:
            out[f.name] = value
    return out


def merge(base: Mapping[str, Any], changes: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` updated by ``changes``; nested sections are updated key by key."""
    out = dict(base)
    for name, value in changes.items():
        if isinstance(value, Mapping) and isinstance(out.get(name), Mapping):
            out[name] = merge(out[name], value)
        else:
            out[name] = value
    return out


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML file into a dict; raise ConfigError naming the file on any problem."""
    import yaml

    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f'{path}: cannot read ({exc.strerror})') from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f'{path}: not valid YAML ({exc})') from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f'{path}: expected a mapping at the top level')
    return data


def _node_key_regex(key: str) -> re.Pattern:
    """rcl's rule for a node key of a parameter file, as a regular expression.

    A key without a leading slash gets one (``controller_node`` is the node
    ``/controller_node``, in the root namespace only); ``/*`` matches one name token and
    ``/**`` any number of them, including none; everything else matches literally.
    """
    if not key.startswith('/'):
        key = '/' + key
    parts = re.split(r'(/\*\*|/\*)', key)
    pattern = ''.join({'/**': r'(?:/\w+)*', '/*': r'(?:/\w+)'}.get(p, re.escape(p))
                      for p in parts)
    return re.compile(pattern)


def _flatten(mapping: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in mapping.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            out.update(_flatten(value, name + '.'))
        else:
            out[name] = value
    return out


def nest(flat: Mapping[str, Any]) -> dict[str, Any]:
    """``{'a.b': 1}`` -> ``{'a': {'b': 1}}`` (dotted parameter names to sections)."""
    out: dict[str, Any] = {}
    for key, value in flat.items():
        parts = key.split('.')
        d = out
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        d[parts[-1]] = value
    return out


def fully_qualified_name(node_name: str, namespace: str = '/') -> str:
    """``/namespace/node_name`` (a name that already starts with ``/`` is returned as is)."""
    if node_name.startswith('/'):
        return node_name
    ns = '/' + namespace.strip('/')
    return (ns.rstrip('/') + '/' + node_name)


def ros_section(data: Mapping[str, Any], node_name: str,
                namespace: str = '/') -> dict[str, Any]:
    """Return the parameters a ROS parameter file gives the node ``namespace/node_name``.

    Follows rcl: every key whose pattern matches the node's fully qualified name applies
    (``/**`` to every node, ``/**/controller_node`` to a controller_node in any namespace, a
    plain ``controller_node`` only to ``/controller_node``), in file order, later values
    overriding earlier ones parameter by parameter (nested sections are merged, not
    replaced). Returns the nested mapping of the ``ros__parameters``.
    """
    fqn = fully_qualified_name(node_name, namespace)
    flat: dict[str, Any] = {}
    for key, block in data.items():
        if not _node_key_regex(str(key)).fullmatch(fqn):
            continue
        if not isinstance(block, Mapping) or 'ros__parameters' not in block:
            raise ConfigError(f'{key}: expected a "ros__parameters" mapping')
        flat.update(_flatten(block['ros__parameters'] or {}))
    return nest(flat)


def declared_only(cls: type, mapping: Mapping[str, Any]) -> dict[str, Any]:
    """Keep the entries of a nested parameter mapping that ``cls`` declares, as rclpy does.

    A node ignores the parameters of a file that it does not declare (a shared ``/**`` block
    carries values for several nodes); the shipped files are checked for typos by the tests.
    """
    out: dict[str, Any] = {}
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key, value in mapping.items():
        f = fields.get(key)
        if f is None:
            continue
        sub = _nested_type(f)
        if sub is not None and isinstance(value, Mapping):
            out[key] = declared_only(sub, value)
        else:
            out[key] = value
    return out


def undeclared(cls: type, mapping: Mapping[str, Any], prefix: str = '') -> list[str]:
    """Dotted names in ``mapping`` that ``cls`` does not declare (typos in a parameter file)."""
    out = []
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key, value in mapping.items():
        f = fields.get(key)
        if f is None:
            out.append(f'{prefix}{key}')
            continue
        sub = _nested_type(f)
        if sub is not None and isinstance(value, Mapping):
            out += undeclared(sub, value, f'{prefix}{key}.')
    return out
