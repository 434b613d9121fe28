"""Reading an input file (spec, measurement, upstream artifact) with one message per failure.

One helper for every file piezoctl reads, so each failure names the file and says what was
wrong in the same words: not found, a directory, not readable, too large, not text.
:func:`read_text_file` (specs, artifacts) decodes UTF-8 (with or without a byte-order mark) and
UTF-16 with a byte-order mark (what spreadsheet programs write for "Unicode text"); anything
else is reported with the offset of the first byte that is not UTF-8. :func:`read_head` gives a
reader that parses the file itself (the measurement loader, numpy's C reader: UTF-8 only) the
same checks and messages.
"""

from __future__ import annotations

import codecs
import os
import stat
from pathlib import Path

from piezoctl.errors import InputError

SPEC_MAX_BYTES = 1 << 20          # 1 MiB: a spec is a page of YAML
ARTIFACT_MAX_BYTES = 256 << 20    # upstream JSON artifacts


def read_text_file(path: str | os.PathLike, what: str = "file", *,
                   error: type[InputError] = InputError,
                   max_bytes: int = SPEC_MAX_BYTES) -> str:
    """The text of ``path``, decoded; raises ``error`` naming the file and ``what`` it should be.

    Regular files, and also pipes (``<(...)`` in a shell) and devices, are read up to
    ``max_bytes``; a directory, a missing file or an unreadable one is reported as such.
    """
    src = os.fspath(path)
    st = check_input_file(path, what, error=error)
    if stat.S_ISREG(st.st_mode) and st.st_size > max_bytes:
        raise error(f"{src}: the {what} is {st.st_size} bytes; piezoctl reads at most "
                    f"{max_bytes} bytes")
    data = read_head(path, what, max_bytes + 1, error=error, checked=True)
    if len(data) > max_bytes:
        raise error(f"{src}: the {what} is larger than {max_bytes} bytes, the most piezoctl "
                    f"reads")
    return decode_text(data, src, what, error)


def read_head(path: str | os.PathLike, what: str, nbytes: int, *,
              error: type[InputError] = InputError, checked: bool = False) -> bytes:
    """The first ``nbytes`` bytes of an input file (all of a shorter one), with the same
    messages as :func:`read_text_file` (for a reader that parses the rest itself)."""
    src = os.fspath(path)
    if not checked:
        check_input_file(path, what, error=error)
    try:
        with open(src, "rb") as fh:
            return fh.read(nbytes)
    except PermissionError:
        raise error(f"{src}: cannot read the {what}: permission denied") from None
    except IsADirectoryError:  # pragma: no cover - raced with the check
        raise error(f"{src}: is a directory, expected a {what}") from None
    except OSError as exc:
        raise error(f"{src}: cannot read the {what}: {exc.strerror or exc}") from None


def check_input_file(path: str | os.PathLike, what: str = "file", *,
                     error: type[InputError] = InputError) -> os.stat_result:
    """The stat of an input file that exists and is not a directory; else ``error``."""
    src = os.fspath(path)
    p = Path(src)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise error(f"{src}: {what} not found") from None
    except NotADirectoryError:
        raise error(f"{src}: {what} not found (a part of the path is a file, not a "
                    f"folder)") from None
    except PermissionError:
        raise error(f"{src}: cannot read the {what}: permission denied") from None
    except OSError as exc:
        raise error(f"{src}: cannot read the {what}: {exc.strerror or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        raise error(f"{src}: is a directory, expected a {what}")
    return st


def decode_text(data: bytes, src: str, what: str = "file",
                error: type[InputError] = InputError) -> str:
    """UTF-8 (optional BOM) or BOM-marked UTF-16 bytes as text; line endings kept."""
    if data.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        try:
            text = data.decode("utf-16")
        except UnicodeDecodeError as exc:
            raise error(f"{src}: the {what} starts with a UTF-16 byte-order mark but is not "
                        f"valid UTF-16 (at byte {exc.start})") from None
    else:
        try:
            text = data.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            bad = data[exc.start:exc.start + 1]
            line = data.count(b"\n", 0, exc.start) + 1
            raise error(f"{src}:{line}: the {what} is not UTF-8 text (byte 0x{bad.hex()} at "
                        f"offset {exc.start}); save it as UTF-8") from None
    if "\x00" in text:
        line = text.count("\n", 0, text.index("\x00")) + 1
        raise error(f"{src}:{line}: the {what} contains a NUL character: it is binary, not "
                    f"text")
    return text
