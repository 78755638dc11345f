"""Writing a gain preset into a TOML config (`ude-offboard tune --write`), with tomlkit so
that everything else in the file (comments, order, formatting, the other presets) stays as
it was. The parsed config (tomllib, config.py) never sees tomlkit's types.

`[presets.NAME]` is added at the end, or replaced where it stands. A replaced preset's own
comments go with it, except the trailing ones after its last key: in tomlkit they belong to
its last sub-table but in the file they introduce what follows (the next preset's heading),
so they are moved to the end of the new one.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import tomlkit
from tomlkit.exceptions import TOMLKitError
from tomlkit.items import AoT, Comment, Table, Whitespace
from tomlkit.toml_document import TOMLDocument

from ude_offboard.errors import ConfigError


def _table(body: Mapping[str, Any], comment: Sequence[str] = ()) -> Table:
    """A tomlkit table for `body`: scalars and lists first, then the sub-tables."""
    t = tomlkit.table()
    for line in comment:
        t.add(tomlkit.comment(line))
    for k, v in body.items():
        if not isinstance(v, Mapping):
            t.add(k, v)
    for k, v in body.items():
        if isinstance(v, Mapping):
            t.add(k, _table(v))
    return t


def _last_table(t: Table) -> Table:
    """The table printed last among `t` and its sub-tables (where trailing comments sit)."""
    for _, item in reversed(t.value.body):
        if isinstance(item, Table):
            return _last_table(item)
        if not isinstance(item, (Comment, Whitespace)):
            break
    return t


def _trailing_trivia(t: Table) -> list[Comment | Whitespace]:
    body = _last_table(t).value.body
    out: list[Comment | Whitespace] = []
    for key, item in reversed(body):
        if key is not None or not isinstance(item, (Comment, Whitespace)):
            break
        out.append(item)
    return out[::-1]


def set_preset(doc: TOMLDocument, name: str, body: Mapping[str, Any],
               comment: Sequence[str] = ()) -> None:
    """Add or replace `[presets.NAME]` in a parsed document (see the module docstring)."""
    if "presets" not in doc:
        doc.add(tomlkit.nl())
        doc.add("presets", tomlkit.table(is_super_table=True))
    presets = doc["presets"]
    if not isinstance(presets, Table) or isinstance(presets, AoT):
        raise ConfigError("presets", "a table of presets", type(presets).__name__)
    new = _table(body, comment)
    old = presets.get(name)
    if isinstance(old, Table):
        trivia = _trailing_trivia(old)
        last = _last_table(new)
        if not trivia or not isinstance(trivia[0], Whitespace):
            last.add(tomlkit.nl())
        for item in trivia:
            last.value.append(None, item)
        n = len(new.value.body)
        presets[name] = new
        # tomlkit then adds a blank line after a replaced table that does not end in one;
        # the moved trivia already holds the original spacing before the next heading.
        if trivia and len(new.value.body) == n + 1 and new.value.body[-1][0] is None \
                and isinstance(new.value.body[-1][1], Whitespace):
            new.value.body.pop()
    elif old is not None:
        raise ConfigError(f"presets.{name}", "a table", type(old).__name__)
    else:
        presets.append(name, new)


def write_preset(path: str | os.PathLike[str], name: str, body: Mapping[str, Any],
                 comment: Sequence[str] = ()) -> None:
    """Add or replace `[presets.NAME]` in the config file at `path`, keeping the rest of it.

    The file is rewritten atomically (a temporary file beside it, then a rename). An
    unreadable or malformed file is a ConfigError naming it."""
    p, text, doc = _load(path)
    set_preset(doc, name, body, comment)
    _save(p, text, doc)


def write_table_values(path: str | os.PathLike[str], table: str, values: Mapping[str, Any],
                       comment: str | None = None) -> None:
    """Set `values` in the top-level `[table]` of the config at `path` (`identify --write`
    into `[flight_stack]`): existing keys keep their place and comments, new ones go at the
    table's end, a missing table is added at the end of the file. Atomic, as write_preset."""
    p, text, doc = _load(path)
    t = doc.get(table)
    if t is None:
        t = tomlkit.table()
        if comment:
            t.add(tomlkit.comment(comment))
        doc.add(tomlkit.nl())
        doc.add(table, t)
        t = doc[table]
    if not isinstance(t, Table):
        raise ConfigError(table, "a table", type(t).__name__)
    for k, v in values.items():
        t[k] = v
    _save(p, text, doc)


def _load(path: str | os.PathLike[str]) -> tuple[Path, str, TOMLDocument]:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(str(p), "a readable TOML file", e.strerror or str(e)) from None
    try:
        return p, text, tomlkit.parse(text)
    except TOMLKitError as e:
        raise ConfigError(str(p), "valid TOML", str(e)) from None


def _save(p: Path, text: str, doc: TOMLDocument) -> None:
    out = tomlkit.dumps(doc)
    if text.endswith("\n"):  # a table added at the end brings a blank line of its own
        out = out.rstrip("\n") + "\n"
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(out)
        os.chmod(tmp, p.stat().st_mode & 0o777)
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
