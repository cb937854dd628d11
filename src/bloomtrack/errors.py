"""bloomtrack's one input-error base class: bad input (a file, a setting, a command-line value) that the user
can mend, reported with the file, the field and what was expected.  Every error class of bloomtrack's own for
bad input derives from it; the CLI prints it as one line (a ValueError raised by anything else is a bug, and
shows its traceback).  It is a ValueError, so code that caught ValueError still does."""

from __future__ import annotations


class InputError(ValueError):
    """Bad input to bloomtrack; the message names the file or setting and what was expected."""
