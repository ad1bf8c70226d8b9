"""The console's pairing endpoints of the remote-controller and camera pages.

  POST /studies/{slug}/participants/{code}/remote   pair the remote page showing a code
  POST /studies/{slug}/participants/{code}/camera   pair the camera page showing a code

  POST /api/studies/{slug}/participants/{code}/devices   the same for any kind, as JSON (below)

The two form routes redirect back (`back`, a /studies/ path, else the participant's page) with
`?<kind>_paired=1` or `?<kind>_error=<message>`: what a page without JavaScript falls back to. The
wizard console pairs with the JSON route instead (a fetch: the page, and the wizard socket that keeps
the robot moving, stay where they are). The tablet's form pairing lives on the questionnaire console
page (which renders its errors); every route calls the same `service.pair_to_participant`.

Every route that takes a pairing code depends on `PairingClaimsAllowed` (429 with Retry-After for a
client address that typed too many wrong codes) and passes `**claim_limits(request)` to
`pair_to_participant` so a wrong code counts. Device pages get their pairing from `page_device`,
which caps the waiting codes of one client address (devices.limits.PairingGuard).
"""

from __future__ import annotations

from typing import Annotated, Any
from urllib.parse import quote

from fastapi import APIRouter, Depends, Form, HTTPException, Request
from fastapi.responses import JSONResponse, RedirectResponse, Response
from sqlalchemy.orm import Session

from study_app.auth.dependencies import CsrfChecked, StudyWriter
from study_app.db import DbSession
from study_app.devices import service
from study_app.devices.exceptions import PairingError
from study_app.devices.limits import PairingGuard, PairingRateLimited
from study_app.devices.models import DevicePairing
from study_app.devices.schemas import PairRequest
from study_app.inputs import PathName
from study_app.studies import service as studies
from study_app.studies.dependencies import (  # StudyEditor: the study's owners, experimenters, admins
    CurrentParticipant,
    CurrentStudy,
    StudyEditor,
)

router = APIRouter()


def client_address(request: Request) -> str:
    return request.client.host if request.client else "unknown"


def pairing_guard(request: Request) -> PairingGuard:
    guard: PairingGuard = request.app.state.pairing_guard
    return guard


def _too_many(exc: PairingRateLimited) -> HTTPException:
    return HTTPException(429, str(exc), headers={"Retry-After": str(exc.retry_after_s)})


def check_pairing_claims(request: Request) -> None:
    """Refuse (429) a pairing attempt from a client address that typed too many wrong codes lately."""
    try:
        pairing_guard(request).check_claim(client_address(request))
    except PairingRateLimited as exc:
        raise _too_many(exc) from exc


PairingClaimsAllowed = Depends(check_pairing_claims)


def claim_limits(request: Request) -> dict[str, Any]:
    """The keyword arguments that make service.pair_to_participant count a wrong code."""
    return {"guard": pairing_guard(request), "client": client_address(request)}


def page_device(request: Request, db: Session, *, kind: str, cookie: str) -> tuple[DevicePairing, str | None]:
    """service.device_for_page for a device page's request: the pairing of its cookie, else a new one
    within the client address's cap of waiting codes (429 with Retry-After past it)."""
    try:
        return service.device_for_page(
            db, request.cookies.get(cookie), kind=kind, ttl_s=request.app.state.settings.pairing_code_ttl_s,
            guard=pairing_guard(request), client=client_address(request),
        )
    except PairingRateLimited as exc:
        db.rollback()
        raise _too_many(exc) from exc


def _pair_and_redirect(
    request: Request, db: DbSession, user: StudyWriter, *, kind: str, slug: str, code: str, pairing_code: str,
    back: str,
) -> Response:
    study = studies.get_study(db, slug=slug)
    participant = studies.get_participant(db, study=study, code=code)
    target = back if back.startswith("/studies/") else f"/studies/{slug}/participants/{code}"
    try:
        service.pair_to_participant(db, kind=kind, code=pairing_code, study=study, participant=participant,
                                    actor=user.username, experimenter_id=user.id, **claim_limits(request))
    except PairingError as exc:
        db.rollback()
        return RedirectResponse(f"{target}?{kind}_error={quote(str(exc)[:300])}", status_code=303)
    return RedirectResponse(f"{target}?{kind}_paired=1", status_code=303)


@router.post("/studies/{slug}/participants/{code}/remote", dependencies=[CsrfChecked, PairingClaimsAllowed])
def pair_remote(
    request: Request, db: DbSession, user: StudyEditor, slug: PathName, code: PathName,
    pairing_code: Annotated[str, Form()], back: Annotated[str, Form()] = "",
) -> Response:
    """Pair the remote-controller page that shows `pairing_code` to this participant."""
    return _pair_and_redirect(request, db, user, kind="remote", slug=slug, code=code, pairing_code=pairing_code, back=back)


@router.post("/studies/{slug}/participants/{code}/camera", dependencies=[CsrfChecked, PairingClaimsAllowed])
def pair_camera(
    request: Request, db: DbSession, user: StudyEditor, slug: PathName, code: PathName,
    pairing_code: Annotated[str, Form()], back: Annotated[str, Form()] = "",
) -> Response:
    """Pair the camera page that shows `pairing_code` to this participant."""
    return _pair_and_redirect(request, db, user, kind="camera", slug=slug, code=code, pairing_code=pairing_code, back=back)


# What the console says once a device is paired (the tablet's line depends on whether its page listens).
_PAIRED_MESSAGES = {
    "remote": "Remote controller paired to {code}: its page shows the controls.",
    "camera": "Camera page paired to {code}: choose \u201cbrowser camera\u201d in the camera panel to use it.",
}


def nudge_paired_page(request: Request, device: DevicePairing) -> int:
    """Tell the device's open pages that they are paired; returns how many listened.

    Only the tablet page waits for a nudge: it listens on the app's push hub, which the questionnaire
    domain keeps in `app.state.tablet_push` (questionnaire.push.hub_of; devices sit under that domain
    and do not import it). No hub yet means no tablet page has connected since the server started.
    The remote and camera pages ask for their own status."""
    hub = getattr(request.app.state, "tablet_push", None)
    if device.kind != "tablet" or hub is None:
        return 0
    return int(hub.notify(device.id, "paired"))


def paired_json(device: DevicePairing, *, participant_code: str, listening: int) -> dict[str, Any]:
    if device.kind == "tablet":
        message = (f"Tablet paired to {participant_code}: it shows the waiting screen." if listening else
                   f"Tablet paired to {participant_code}. Its page is not connected right now; "
                   "it shows the waiting screen once it is.")
    else:
        message = _PAIRED_MESSAGES[device.kind].format(code=participant_code)
    paired_at = device.paired_at.isoformat(timespec="seconds") + "Z" if device.paired_at else None
    return {"kind": device.kind, "device_id": device.id, "participant": participant_code, "paired_at": paired_at,
            "listening": listening, "message": message}


@router.post("/api/studies/{slug}/participants/{code}/devices",
             dependencies=[CsrfChecked, PairingClaimsAllowed])
def pair_device_json(
    request: Request, db: DbSession, user: StudyEditor, study: CurrentStudy, participant: CurrentParticipant,
    body: PairRequest,
) -> Response:
    """Pair the tablet, remote or camera page showing `pairing_code` to this participant; answers
    200 with the pairing (and a line to show), or 400 with the reason (a wrong code counts against
    the client address as in the form routes)."""
    try:
        device = service.pair_to_participant(db, kind=body.kind, code=body.pairing_code, study=study,
                                             participant=participant, actor=user.username,
                                             experimenter_id=user.id, **claim_limits(request))
    except PairingRateLimited as exc:
        db.rollback()
        raise _too_many(exc) from exc
    except PairingError as exc:
        db.rollback()
        return JSONResponse({"detail": str(exc)}, status_code=400)
    listening = nudge_paired_page(request, device)
    return JSONResponse(paired_json(device, participant_code=participant.code, listening=listening))
