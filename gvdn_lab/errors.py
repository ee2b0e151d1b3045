"""The one exception type for user mistakes, so CLIs can print it as one line (``gvdn.errors`` is this)."""


class GvdnError(ValueError):
    """Bad user input: a wrong graph, a bad number, a corrupted or mismatched file.

    The CLIs catch it and print ``error: <message>`` with a non-zero exit; anything
    else is a bug and keeps its traceback.
    """


def one_line(text: object) -> str:
    """A (library's, or a file's) multi-line message as one line: lines stripped and joined, caret markers dropped,
    control characters (a terminal's escape codes) shown as ``?``."""
    lines = [line.strip() for line in str(text).splitlines()]
    joined = " ".join(line for line in lines if line and not line.startswith("^"))
    return "".join("?" if ord(c) < 32 or ord(c) == 127 else c for c in joined)
