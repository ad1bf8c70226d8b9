"""An admin deletes a participant with a camera recording from the study page, in real Chromium: the
wrong confirmation deletes nothing, the right one removes the recording files from the data dir."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from sqlalchemy.orm import Session
from support import PASSWORD, LiveServer, make_user

from study_app import recordings
from study_app.live.recorder import BlockRecorder
from study_app.studies import service


def test_admin_deletes_a_participant_and_their_recording(
    live_server: LiveServer, live_db: Session, page, artifacts: Path  # type: ignore[no-untyped-def]
) -> None:
    make_user(live_db, "root", role="admin")
    study = service.create_study(live_db, design=service.load_preset("paper"), actor="t")
    participant = service.register_participant(live_db, study=study, actor="t", code="P01",
                                               demographics={"age": 30})
    service.register_participant(live_db, study=study, actor="t", code="P02")
    settings = live_server.settings
    block = participant.blocks[0]
    # A recording as the live pipeline writes it (the recorder directly: no camera needed).
    stem = recordings.recording_stem(settings, study_id=study.id, participant_id=participant.id, period=1,
                                     block_id=block.id)
    recorder = BlockRecorder(stem, {"block_id": block.id, "study": study.slug, "participant": "P01"}, fps=10.0)
    for index in range(10):
        recorder.write(np.zeros((48, 64, 3), np.uint8), 10**12 + index * 10**8, None, False)
    recorder.close()
    folder = recordings.participant_dir(settings, study_id=study.id, participant_id=participant.id)
    assert sorted(p.suffix for p in folder.iterdir()) == [".avi", ".json", ".npz"]

    page.goto(live_server.url + "/login")
    page.fill("input[name=username]", "root")
    page.fill("input[name=password]", PASSWORD)
    page.click("button[type=submit]")
    page.wait_for_url("**/studies")
    page.goto(f"{live_server.url}/studies/{study.slug}")
    row = page.locator("#participants tr", has_text="P01")
    row.locator("summary:has-text('Delete')").click()
    row.locator("input[name=confirm]").fill("P02")  # the wrong code: refused, nothing deleted
    row.locator("button:has-text('Delete personal data')").click()
    page.wait_for_load_state()
    assert "Type the participant code P01 to confirm" in page.locator(".alert.error").inner_text()
    assert folder.exists()

    row = page.locator("#participants tr", has_text="P01")
    row.locator("summary:has-text('Delete')").click()
    row.locator("input[name=confirm]").fill("P01")
    row.locator("button:has-text('Delete personal data')").click()
    page.wait_for_url(f"**/studies/{study.slug}")
    assert "Deleted the personal data of P01: 3 recording files" in page.locator("#notice").inner_text()
    assert "deleted" in page.locator("#participants tr", has_text="P01").inner_text()
    assert page.locator("#participants tr", has_text="P02").locator("summary").count() == 1
    page.screenshot(path=str(artifacts / "participant_deleted.png"), full_page=True)
    assert not folder.exists()
    assert recordings.list_recordings(settings, study_id=study.id) == []
