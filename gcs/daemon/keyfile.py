"""``--signing-key FILE``: the 32-byte MAVLink 2 signing secret, stored as 64 hex characters.

The file holds the key as hex (upper or lower case, surrounding whitespace and a trailing newline
allowed, nothing else). :func:`read_signing_key` raises :class:`KeyFileError` with a message that
says what is wrong; the command lines turn it into exit status 2.
"""

from __future__ import annotations

import os
import string


class KeyFileError(ValueError):
    """The signing key file is missing, unreadable or not 64 hex characters."""


def parse_signing_key(text: str, where: str = "signing key") -> bytes:
    """The 32 bytes of a 64-hex-character key text."""
    t = text.strip()
    if len(t) != 64 or any(c not in string.hexdigits for c in t):
        raise KeyFileError(
            f"{where}: expected the 32-byte key as 64 hex characters, got {len(t)} characters"
            + ("" if all(c in string.hexdigits for c in t) else " (not all hex)")
        )
    return bytes.fromhex(t)


def read_signing_key(path: str | os.PathLike[str]) -> bytes:
    """Read and check the key file at ``path``."""
    try:
        with open(path, encoding="ascii", errors="strict") as fh:
            text = fh.read(4096)
    except (OSError, UnicodeDecodeError) as exc:
        raise KeyFileError(f"{path}: cannot read the signing key: {exc}") from exc
    return parse_signing_key(text, str(path))
