"""The one exception type that user-facing commands turn into a single error line."""


class NdivError(Exception):
    """A user-facing failure: bad input, a foreign or corrupt file. The message is one line."""


class DatasetError(NdivError):
    """A file that is not a valid ndiv dataset: foreign, wrong version, corrupt or truncated."""


class Interrupted(BaseException):
    """Ctrl-C or SIGTERM under the command-line programs (io/signals.py). Not a KeyboardInterrupt, which
    click would catch, print a blank line for and re-raise as an Abort: the programs print one line."""
