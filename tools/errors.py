"""The one error the engines raise for input they cannot work with; the command line reports it in one line."""
from __future__ import annotations


class InputError(ValueError):
    """Input a tool cannot work with (a missing file, an allocation that does not add up, a port in use, ...).

    The message says what is wrong in one sentence; `vchain` prints it as one line on stderr and exits with
    status 2, as for its own usage errors.
    """
