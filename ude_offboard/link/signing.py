"""MAVLink 2 signing keys: a file holding the 32-byte secret as 64 hex digits.

`--signing-key-file PATH`, or the environment variable UDE_SIGNING_KEY_FILE, names it. The
key is never logged: a signed flight's log says only that it was signed (and the key's
SHA-256 fingerprint's first 8 hex digits, so two logs can be matched to one key).
"""

from __future__ import annotations

import hashlib
import os
import string
from pathlib import Path

from ude_offboard.errors import ConfigError

KEY_FILE_ENV = "UDE_SIGNING_KEY_FILE"
KEY_BYTES = 32


def key_file_from(arg: str | None) -> str | None:
    """The key file the user named: the option, else the environment variable, else None."""
    return arg if arg else (os.environ.get(KEY_FILE_ENV) or None)


def read_signing_key(path: str | Path) -> bytes:
    """The 32-byte key in `path` (64 hex digits, surrounding white space allowed)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="ascii").strip()
    except OSError as e:
        raise ConfigError("--signing-key-file", "a readable key file", f"{p}: "
                          f"{e.strerror or e}") from None
    except UnicodeDecodeError:
        raise ConfigError("--signing-key-file", "64 hex digits", f"{p}: binary data") from None
    if len(text) != 2 * KEY_BYTES or any(c not in string.hexdigits for c in text):
        raise ConfigError("--signing-key-file", f"{2 * KEY_BYTES} hex digits (a 32-byte key)",
                          f"{p}: {len(text)} characters")
    return bytes.fromhex(text)


def fingerprint(key: bytes) -> str:
    """A short, non-secret name of a key: the first 8 hex digits of its SHA-256."""
    return hashlib.sha256(key).hexdigest()[:8]
