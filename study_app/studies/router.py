from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Form, Request, UploadFile
from fastapi.responses import RedirectResponse, Response

from study_app.auth.dependencies import Admin, CsrfChecked, CurrentExperimenter, StudyWriter
from study_app.db import DbSession
from study_app.studies import service
from study_app.studies.dependencies import CurrentParticipant, CurrentStudy
from study_app.studies.exceptions import ParticipantBusy, StudyError
from study_app.templating import render

router = APIRouter()
MAX_DESIGN_BYTES = 256 * 1024


@router.get("/")
def home() -> Response:
    return RedirectResponse("/studies", status_code=303)


@router.get("/studies")
def studies_page(request: Request, db: DbSession, user: CurrentExperimenter) -> Response:
    return render(
        request, "studies/list.html", studies=service.list_studies(db), presets=service.list_presets()
    )


def _studies_page_with_error(request: Request, db: DbSession, message: str) -> Response:
    return render(
        request,
        "studies/list.html",
        status_code=400,
        error=message,
        studies=service.list_studies(db),
        presets=service.list_presets(),
    )


@router.post("/studies", dependencies=[CsrfChecked])
def create_from_preset(
    request: Request,
    db: DbSession,
    user: StudyWriter,
    preset: Annotated[str, Form()],
    slug: Annotated[str, Form()] = "",
    title: Annotated[str, Form()] = "",
) -> Response:
    try:
        design = service.load_preset(preset)
        overrides = {k: v.strip() for k, v in {"slug": slug, "title": title}.items() if v.strip()}
        design = type(design).model_validate({**design.model_dump(), **overrides})
        study = service.create_study(db, design=design, actor=user.username, experimenter_id=user.id)
    except ValueError as exc:  # StudyError, YamlError and pydantic's ValidationError are ValueErrors
        return _studies_page_with_error(request, db, str(exc))
    return RedirectResponse(f"/studies/{study.slug}", status_code=303)


@router.post("/studies/upload", dependencies=[CsrfChecked])
async def create_from_yaml(
    request: Request, db: DbSession, user: StudyWriter, design: UploadFile
) -> Response:
    raw = await design.read(MAX_DESIGN_BYTES + 1)
    if len(raw) > MAX_DESIGN_BYTES:
        return _studies_page_with_error(
            request, db, f"{design.filename}: larger than 256 KiB; is it a design?"
        )
    try:
        text = raw.decode("utf-8")
        parsed = service.parse_design(text, filename=design.filename or "upload.yaml")
        study = service.create_study(db, design=parsed, actor=user.username, experimenter_id=user.id)
    except UnicodeDecodeError:
        return _studies_page_with_error(request, db, f"{design.filename}: not UTF-8 text.")
    except ValueError as exc:
        return _studies_page_with_error(request, db, str(exc))
    return RedirectResponse(f"/studies/{study.slug}", status_code=303)


@router.get("/studies/{slug}")
def study_page(request: Request, user: CurrentExperimenter, study: CurrentStudy) -> Response:
    return render(request, "studies/detail.html", study=study, balance=service.order_balance(study),
                  notice=request.session.pop("study_notice", None))


@router.post("/studies/{slug}/participants", dependencies=[CsrfChecked])
def register(
    request: Request,
    db: DbSession,
    user: StudyWriter,
    study: CurrentStudy,
    code: Annotated[str, Form()] = "",
    age: Annotated[str, Form()] = "",
    gender: Annotated[str, Form()] = "",
) -> Response:
    slug = study.slug
    try:
        service.register_participant(
            db,
            study=study,
            actor=user.username,
            experimenter_id=user.id,
            code=code,
            demographics=service.demographics_from_form(age=age, gender=gender),
        )
    except StudyError as exc:
        db.rollback()
        study = service.get_study(db, slug=slug)
        return render(
            request,
            "studies/detail.html",
            status_code=400,
            error=str(exc),
            study=study,
            balance=service.order_balance(study),
        )
    return RedirectResponse(f"/studies/{slug}", status_code=303)


@router.get("/studies/{slug}/participants/{code}")
def participant_page(
    request: Request, user: CurrentExperimenter, study: CurrentStudy, participant: CurrentParticipant
) -> Response:
    return render(request, "studies/participant.html", study=study, participant=participant)


@router.post("/studies/{slug}/participants/{code}/exclude", dependencies=[CsrfChecked])
def exclude(
    request: Request,
    db: DbSession,
    user: StudyWriter,
    study: CurrentStudy,
    participant: CurrentParticipant,
    reason: Annotated[str, Form()] = "",
) -> Response:
    try:
        service.exclude_participant(
            db, participant=participant, reason=reason, actor=user.username, experimenter_id=user.id
        )
    except StudyError as exc:
        return render(
            request,
            "studies/participant.html",
            status_code=400,
            error=str(exc),
            study=study,
            participant=participant,
        )
    return RedirectResponse(f"/studies/{study.slug}/participants/{participant.code}", status_code=303)


@router.post("/studies/{slug}/participants/{code}/delete", dependencies=[CsrfChecked])
def delete_participant(
    request: Request,
    db: DbSession,
    user: Admin,
    study: CurrentStudy,
    participant: CurrentParticipant,  # unknown: 404, nothing touched
    confirm: Annotated[str, Form()] = "",
) -> Response:
    """Admins only, confirmed by typing the code: erase the participant's personal data (audited)."""
    slug = study.slug
    live = getattr(request.app.state, "live", None)
    try:
        if confirm.strip() != participant.code:
            raise StudyError(f"Type the participant code {participant.code} to confirm; nothing was deleted.")
        if live is not None and any(b.id in live.sessions for b in participant.blocks):
            # A recording being written would come back after its folder is deleted.
            raise ParticipantBusy(f"The camera of {participant.code}'s block is on: stop it first. "
                                  "Nothing was deleted.")
        counts = service.delete_participant(
            db, request.app.state.settings, participant=participant, actor=user.username, experimenter_id=user.id
        )
    except StudyError as exc:
        db.rollback()
        study = service.get_study(db, slug=slug)
        return render(
            request,
            "studies/detail.html",
            status_code=409 if isinstance(exc, ParticipantBusy) else 400,
            error=str(exc),
            study=study,
            balance=service.order_balance(study),
        )
    request.session["study_notice"] = (
        f"Deleted the personal data of {participant.code}: {counts['recording_files']} recording files, "
        f"{counts['responses']} questionnaire responses ({counts['answers']} answers), "
        f"{counts['device_pairings']} device pairings. The code stays as a tombstone."
    )
    return RedirectResponse(f"/studies/{slug}", status_code=303)
