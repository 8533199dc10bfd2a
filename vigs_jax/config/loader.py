"""Reading config YAML: files, bundled names, and the text stored in run files.

PyYAML resolves scalars by YAML 1.1, which reads ``1e-5``, ``5.0e7`` written
without a dot or an exponent sign as strings; :class:`Loader` adds the YAML 1.2
float spellings so that every number a user writes is a number. Only plain data is
accepted (the safe loader refuses ``!!python/...`` tags); syntax errors, empty
documents and non-mapping documents are refused with a :class:`ConfigError` that
names the file (and the line and column where YAML knows them).
"""
from __future__ import annotations

import re
from pathlib import Path

import yaml

from .typed import ConfigError

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


class Loader(yaml.SafeLoader):
    """SafeLoader with YAML 1.2 floats (1e-5, 1E3, .5, -.5e3 are numbers)."""


Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                 |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                 |[-+]?\.[0-9][0-9_]*(?:[eE][-+]?[0-9]+)?
                 |[-+]?\.(?:inf|Inf|INF)
                 |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


def _where(e: yaml.YAMLError) -> str:
    mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
    return f"line {mark.line + 1}, column {mark.column + 1}" if mark is not None else "unknown position"


def parse_yaml(text: str, source: str = "<text>") -> dict:
    """The mapping of one YAML document; ``source`` names it in messages (a path)."""
    try:
        data = yaml.load(text, Loader=Loader)  # noqa: S506 - Loader is a SafeLoader subclass
    except yaml.constructor.ConstructorError as e:
        # the safe loader builds no Python objects: !!python/... and unknown tags end here
        raise ConfigError(f"{source}: {_where(e)}: {e.problem} (a config holds plain YAML data only)") from None
    except yaml.YAMLError as e:
        problem = getattr(e, "problem", None) or str(e)
        raise ConfigError(f"{source}: invalid YAML at {_where(e)}: {problem}") from None
    if data is None:
        raise ConfigError(f"{source}: empty config (no YAML mapping in it)")
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: the top level must be a mapping of sections, got a {type(data).__name__}")
    return data


def resolve(path: str | Path, what: str = "config file", bundled: bool = True) -> Path:
    """A path, or (``bundled``) a bundled name (e.g. 'demo') looked up in the configs folder."""
    p = Path(path)
    # no suffix test: bundled names such as natconv_ra2.9e4 have a dot
    if bundled and not p.exists() and (CONFIG_DIR / f"{path}.yaml").exists():
        p = CONFIG_DIR / f"{path}.yaml"
    if not p.exists():
        raise ConfigError(f"{what} not found: {path}")
    if p.is_dir():
        raise ConfigError(f"{what} {path} is a directory, not a YAML file")
    return p


def read_yaml(path: str | Path, what: str = "config file", bundled: bool = True) -> dict:
    """The top-level mapping of a YAML file (or bundled name); see :func:`parse_yaml`."""
    p = resolve(path, what, bundled)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{what} {p} cannot be read: {e}") from None
    return parse_yaml(text, str(p))
