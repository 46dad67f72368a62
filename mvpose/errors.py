"""Errors that the command line reports as one line naming the file and the problem."""


class MvposeError(Exception):
    """A user-facing error: bad input, a missing file, an impossible request.

    The CLI prints ``error: <message>`` and exits non-zero; no traceback.
    """


class InputError(MvposeError):
    """A file or folder given by the user is missing, unreadable or malformed."""


class CalibrationError(InputError):
    """A calibration file is missing a field, holds non-numeric values or does not fit the images."""
