class StudyError(ValueError):
    """A request about studies that cannot be carried out; the message says why."""


class StudyNotFound(StudyError):
    pass


class ParticipantNotFound(StudyError):
    pass


class StudyConflict(StudyError):
    pass


class ParticipantBusy(StudyConflict):
    """The participant's block is running: their data is still being written."""


class SeedLocked(StudyConflict):
    """The seed cannot change: participants were allocated from it."""
