"""One exception type for every user-facing error: the CLI prints its message and exits 2."""


class VmlabError(Exception):
    """Bad input or an impossible request. The message names the file, key and allowed values."""


class IntegrityError(VmlabError):
    """A stored file is damaged, truncated or altered. The message names it and how to recover."""
