"""The study and participant a route's path names (`{slug}`, `{code}`): unknown ones answer 404
through the app's StudyNotFound / ParticipantNotFound handlers."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends

from study_app.db import DbSession
from study_app.studies import service
from study_app.studies.models import Participant, Study


def current_study(db: DbSession, slug: str) -> Study:
    return service.get_study(db, slug=slug)


CurrentStudy = Annotated[Study, Depends(current_study)]


def current_participant(db: DbSession, study: CurrentStudy, code: str) -> Participant:
    return service.get_participant(db, study=study, code=code)


CurrentParticipant = Annotated[Participant, Depends(current_participant)]
