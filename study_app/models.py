"""Imports every table so that Alembic and the tests see the whole metadata."""

from study_app.audit import Audit
from study_app.auth.models import Experimenter
from study_app.db import Base
from study_app.devices.models import DevicePairing
from study_app.events.models import Event
from study_app.questionnaire.models import Answer, Response
from study_app.studies.models import Block, Condition, Participant, Study, Trial

__all__ = [
    "Answer",
    "Audit",
    "Base",
    "Block",
    "Condition",
    "DevicePairing",
    "Event",
    "Experimenter",
    "Participant",
    "Response",
    "Study",
    "Trial",
]
