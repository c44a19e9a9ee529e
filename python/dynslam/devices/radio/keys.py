"""The link's shared key: from a file or an environment variable, never from the repository.

A key is 16 to 64 bytes written as hex (whitespace ignored). Look-up order of :func:`load_key`:
an explicit ``path``; else ``$DYNSLAM_LORA_KEY`` (hex); else ``$DYNSLAM_LORA_KEY_FILE`` (a path).
Key files must not be readable by other users (refused) and should not be readable by the group
(warned). Make one with ``python -c "import os; print(os.urandom(32).hex())" > key && chmod 600 key``
or :func:`write_key_file`.
"""

from __future__ import annotations

import os
import stat
import warnings
from pathlib import Path

from dynslam.errors import DynslamError

__all__ = ["ENV_KEY", "ENV_KEY_FILE", "KeyFileError", "generate_key", "load_key", "parse_key",
           "write_key_file"]

ENV_KEY = "DYNSLAM_LORA_KEY"
ENV_KEY_FILE = "DYNSLAM_LORA_KEY_FILE"
MIN_KEY_BYTES = 16
MAX_KEY_BYTES = 64


class KeyFileError(DynslamError):
    """No key, or a key that cannot be used. The message says where it was looked for."""


def generate_key(n_bytes: int = 32) -> bytes:
    return os.urandom(n_bytes)


def parse_key(text: str, source: str) -> bytes:
    """Hex text to key bytes; ``source`` names where the text came from, for the message."""
    compact = "".join(text.split())
    if compact.lower().startswith("0x"):
        compact = compact[2:]
    try:
        key = bytes.fromhex(compact)
    except ValueError:
        raise KeyFileError(f"{source}: the key must be hex digits (e.g. 64 of them for "
                           f"32 bytes)") from None
    if not MIN_KEY_BYTES <= len(key) <= MAX_KEY_BYTES:
        raise KeyFileError(f"{source}: key of {len(key)} bytes; expected {MIN_KEY_BYTES} to "
                           f"{MAX_KEY_BYTES} bytes ({2 * MIN_KEY_BYTES} to {2 * MAX_KEY_BYTES} "
                           f"hex digits)")
    return key


def _read_key_file(path: Path, allow_insecure: bool) -> bytes:
    try:
        st = path.stat()
    except FileNotFoundError:
        raise KeyFileError(f"{path}: key file not found") from None
    except OSError as exc:
        raise KeyFileError(f"{path}: cannot read the key file: {exc.strerror}") from None
    if not stat.S_ISREG(st.st_mode):
        raise KeyFileError(f"{path}: not a regular file")
    if os.name == "posix":
        if st.st_mode & stat.S_IROTH and not allow_insecure:
            raise KeyFileError(f"{path}: key file is readable by every user (mode "
                               f"{stat.S_IMODE(st.st_mode):o}); run chmod 600 {path}")
        if st.st_mode & (stat.S_IRGRP | stat.S_IWGRP | stat.S_IWOTH):
            warnings.warn(f"{path}: key file is accessible to its group or writable by others "
                          f"(mode {stat.S_IMODE(st.st_mode):o}); chmod 600 recommended",
                          stacklevel=3)
    try:
        text = path.read_text(encoding="ascii")
    except UnicodeDecodeError:
        raise KeyFileError(f"{path}: the key file must hold hex text") from None
    except OSError as exc:
        raise KeyFileError(f"{path}: cannot read the key file: {exc.strerror}") from None
    return parse_key(text, str(path))


def load_key(path: str | os.PathLike[str] | None = None, *, allow_insecure: bool = False,
             environ: dict[str, str] | None = None) -> bytes:
    """The link key: from ``path``, else ``$DYNSLAM_LORA_KEY`` (hex), else the file named by
    ``$DYNSLAM_LORA_KEY_FILE``. Raises :class:`KeyFileError` with what was tried."""
    env = os.environ if environ is None else environ
    if path is not None:
        return _read_key_file(Path(path), allow_insecure)
    if env.get(ENV_KEY):
        return parse_key(env[ENV_KEY], f"${ENV_KEY}")
    if env.get(ENV_KEY_FILE):
        return _read_key_file(Path(env[ENV_KEY_FILE]), allow_insecure)
    raise KeyFileError(f"no LoRa link key: give a key file, or set ${ENV_KEY} to the key in hex "
                       f"or ${ENV_KEY_FILE} to a key file's path")


def write_key_file(path: str | os.PathLike[str], key: bytes | None = None) -> bytes:
    """Write ``key`` (a new random 32-byte key if ``None``) as hex to a new file of mode 0600."""
    key = generate_key() if key is None else key
    parse_key(key.hex(), "key")  # length check
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as fh:
        fh.write(key.hex() + "\n")
    return key
