"""The one error type raised for unusable calibration data."""


class CalibrationError(ValueError):
    """A calibration file or rig is malformed; the message names the file and the field."""

    def __init__(self, source: str, field: str, problem: str) -> None:
        self.source = source
        self.field = field
        self.problem = problem
        super().__init__(f"{source}: field '{field}': {problem}")
