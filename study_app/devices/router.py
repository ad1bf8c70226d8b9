"""The console's pairing endpoints of the remote-controller and camera pages.

  POST /studies/{slug}/participants/{code}/remote   pair the remote page showing a code
  POST /studies/{slug}/participants/{code}/camera   pair the camera page showing a code

Both redirect back (`back`, a /studies/ path, else the participant's page) with `?<kind>_paired=1`
or `?<kind>_error=<message>`. The tablet's pairing lives on the questionnaire console page (which
renders its errors) and calls the same `service.pair_to_participant`.
"""

from __future__ import annotations

from typing import Annotated
from urllib.parse import quote

from fastapi import APIRouter, Form
from fastapi.responses import RedirectResponse, Response

from study_app.auth.dependencies import CsrfChecked, StudyWriter
from study_app.db import DbSession
from study_app.devices import service
from study_app.devices.exceptions import PairingError
from study_app.studies import service as studies

router = APIRouter()


def _pair_and_redirect(
    db: DbSession, user: StudyWriter, *, kind: str, slug: str, code: str, pairing_code: str, back: str
) -> Response:
    study = studies.get_study(db, slug=slug)
    participant = studies.get_participant(db, study=study, code=code)
    target = back if back.startswith("/studies/") else f"/studies/{slug}/participants/{code}"
    try:
        service.pair_to_participant(db, kind=kind, code=pairing_code, study=study, participant=participant,
                                    actor=user.username, experimenter_id=user.id)
    except PairingError as exc:
        db.rollback()
        return RedirectResponse(f"{target}?{kind}_error={quote(str(exc)[:300])}", status_code=303)
    return RedirectResponse(f"{target}?{kind}_paired=1", status_code=303)


@router.post("/studies/{slug}/participants/{code}/remote", dependencies=[CsrfChecked])
def pair_remote(
    db: DbSession, user: StudyWriter, slug: str, code: str,
    pairing_code: Annotated[str, Form()], back: Annotated[str, Form()] = "",
) -> Response:
    """Pair the remote-controller page that shows `pairing_code` to this participant."""
    return _pair_and_redirect(db, user, kind="remote", slug=slug, code=code, pairing_code=pairing_code, back=back)


@router.post("/studies/{slug}/participants/{code}/camera", dependencies=[CsrfChecked])
def pair_camera(
    db: DbSession, user: StudyWriter, slug: str, code: str,
    pairing_code: Annotated[str, Form()], back: Annotated[str, Form()] = "",
) -> Response:
    """Pair the camera page that shows `pairing_code` to this participant."""
    return _pair_and_redirect(db, user, kind="camera", slug=slug, code=code, pairing_code=pairing_code, back=back)
