"""One exception type for every user-facing error: the CLI prints its message and exits 2."""


class VmlabError(Exception):
    """Bad input or an impossible request. The message names the file, key and allowed values."""


def where(file=None, key=None):
    """'file: key' prefix for error messages."""
    parts = [str(p) for p in (file, key) if p]
    return ": ".join(parts) + (": " if parts else "")
