"""The locator's one exception: a measurement that cannot be trusted."""


class LocateFailure(Exception):  # noqa: N818 (a failure is an outcome, not an error)
    """A measurement that cannot be trusted; the message says why."""
