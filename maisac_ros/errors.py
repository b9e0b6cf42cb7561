"""The one error type for bad user input (config values, CLI arguments, design files, node parameters)."""


class MaisacInputError(ValueError):
    """Bad user input: names the field and what is allowed.

    The CLI prints ``str(err)`` on one line and exits with status 2; nodes log it and refuse the
    value. Internal bugs use ordinary exceptions and are allowed to traceback.
    """

    def __init__(self, field: str, allowed: str, got: object = None):
        self.field = field
        self.allowed = allowed
        self.got = got
        got_txt = '' if got is None else f' (got {got!r})'
        super().__init__(f'{field}: must be {allowed}{got_txt}')


class ParameterError(MaisacInputError):
    """An invalid node parameter (wrong type, out of range, unknown name)."""
