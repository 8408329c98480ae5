"""The experimenter console's access token: made on the bridge's first start, kept in its state
directory (``console.token``, mode 0600) and reused on every restart, so a console URL printed
once stays valid. Anyone who has it can pause, redo or end the session: it is a password."""

from __future__ import annotations

import logging
import os
import re
import secrets
from pathlib import Path

__all__ = ["TOKEN_FILE", "console_token", "valid_token"]

log = logging.getLogger("sc.viz_bridge.console")

TOKEN_FILE = "console.token"
_TOKEN = re.compile(r"^[A-Za-z0-9_-]{32,128}$")


def valid_token(text: str) -> bool:
    """Whether ``text`` has the shape of a token this module makes (URL-safe, 32-128 characters)."""
    return bool(_TOKEN.match(text))


def console_token(state_dir: Path) -> str:
    """The token kept in ``state_dir``; made (and written with mode 0600) when there is none, or
    when the file holds something that is no token (logged: an old console URL stops working).
    A token file that others may read is made private again."""
    path = Path(state_dir) / TOKEN_FILE
    try:
        text = path.read_text(encoding="ascii").strip()
    except FileNotFoundError:
        text = None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(
            f"--state-dir: cannot read the console token {path} ({exc}); delete it to make a new one"
        ) from exc
    if text is not None and valid_token(text):
        if path.stat().st_mode & 0o077:
            log.warning("console token %s was readable by others: made private (mode 0600)", path)
            path.chmod(0o600)
        return text
    if text is not None:
        log.warning("console token %s holds no token: a new one is made (old console URLs stop working)", path)
    token = secrets.token_urlsafe(32)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{TOKEN_FILE}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.write(fd, (token + "\n").encode("ascii"))
    finally:
        os.close(fd)
    tmp.replace(path)  # whole or not at all
    return token
