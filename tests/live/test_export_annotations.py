"""export-gestures --from annotations: which annotated segments become clips, with exactly which frames,
label and subject; finished passes only; what several annotators agree on; participants left out;
segments that could not be cut, counted; the CLI's output and refusals. Recordings are written by the
real recorder (synthetic landmarks that encode the frame index), and one by the live pipeline from a
dataset clip (real MediaPipe)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sqlalchemy.orm import Session

from study_app import recordings
from study_app.clock import utcnow
from study_app.config import Settings
from study_app.live.export import Span, agreed_spans, export_gestures
from study_app.live.recorder import BlockRecorder
from study_app.review.models import Annotation, AnnotationPass
from study_app.studies import service as studies
from study_app.studies.models import Block, Participant, Study

pytest.importorskip("gesture_model.datasets", reason="export-gestures needs the gesture_model package")

START = 1_000_000_000_000  # the recording's first frame, monotonic ns
S = 1_000_000_000


def at(seconds: float) -> int:
    return START + round(seconds * S)


def record_block(settings: Settings, participant: Participant, block: Block, frames: int = 60) -> None:
    """10 fps from START; nobody in view in the first 5 frames; pose value of frame i: i / 100."""
    stem = recordings.recording_stem(settings, study_id=participant.study_id, participant_id=participant.id,
                                     period=block.period, block_id=block.id)
    recorder = BlockRecorder(stem, {"block_id": block.id, "participant": participant.code}, fps=10.0)
    for index in range(frames):
        pose = np.full((33, 4), index / 100, np.float32)
        recorder.write(np.zeros((48, 64, 3), np.uint8), START + index * S // 10, pose if index >= 5 else None,
                       index >= 5)
    recorder.close()


def annotator(db: Session, name: str) -> int:
    from study_app.auth.service import create_experimenter

    return create_experimenter(db, username=name, password="a-long-password-1", role="experimenter").id


def add_pass(db: Session, block: Block, annotator_id: int, segments: list[tuple[int, int, str]], *,
             finished: bool = True, codes: tuple[tuple[int, int, str], ...] = ()) -> None:
    """One annotator's pass over a block: gesture segments and code-track segments, times in ns."""
    coding = AnnotationPass(block_id=block.id, annotator_id=annotator_id, finished_at=utcnow() if finished else None)
    db.add(coding)
    db.flush()
    for track, items in (("gesture", segments), ("code", codes)):
        for onset_ns, offset_ns, label in items:
            db.add(Annotation(pass_id=coding.id, block_id=block.id, annotator_id=annotator_id, track=track,
                              onset_ns=onset_ns, offset_ns=offset_ns, label=label, note=""))
    db.commit()


def annotate(db: Session, block: Block, annotator_id: int, segments: list[tuple[float, float, str]], *,
             finished: bool = True, codes: tuple[tuple[float, float, str], ...] = ()) -> None:
    """The same, times in seconds from START."""
    add_pass(db, block, annotator_id, [(at(a), at(b), label) for a, b, label in segments], finished=finished,
             codes=tuple((at(a), at(b), label) for a, b, label in codes))


@pytest.fixture
def study(db: Session) -> Study:
    return studies.create_study(db, design=studies.load_preset("paper"), actor="t")


def register(db: Session, study: Study, code: str) -> Participant:
    return studies.register_participant(db, study=study, actor="t", code=code)


def export(db: Session, settings: Settings, study: Study, out: Path, **options: object):  # type: ignore[no-untyped-def]
    return export_gestures(db, settings, study_slug=study.slug, out=out, source="annotations", **options)


def first_values(dataset, clip_id: str) -> list[int]:  # type: ignore[no-untyped-def]
    return [round(float(v) * 100) for v in dataset.pose[clip_id][:, 0, 0]]


def test_a_segment_is_a_clip_of_exactly_its_frames(db: Session, settings: Settings, study: Study,
                                                   tmp_path: Path) -> None:
    GestureDataset = pytest.importorskip("gesture_model.datasets").GestureDataset
    participant = register(db, study, "P07")
    block = participant.blocks[0]
    record_block(settings, participant, block)
    alice = annotator(db, "alice")
    annotate(db, block, alice, [(1.05, 2.0, "left"), (0.0, 0.8, "stop"), (3.0, 4.5, "no_gesture"),
                                (4.6, 5.5, "come")], codes=((1.0, 2.0, "wizard_error"),))

    dataset = export(db, settings, study, tmp_path / "out")
    rows = dataset.manifest.to_dict("records")
    # In time order; the code track is not a gesture and writes nothing.
    assert [(r["subject"], r["gesture"], r["kind"]) for r in rows] == [
        ("P07", "stop", "static"), ("P07", "left", "static"), ("P07", "no_gesture", "dynamic"),
        ("P07", "come", "dynamic")]
    reloaded = GestureDataset.load(tmp_path / "out")
    by_label = {r["gesture"]: r for r in rows}
    # left: frames at 1.1 .. 2.0 s (1.05 s falls between frames 10 and 11), both ends included
    assert first_values(reloaded, by_label["left"]["clip_id"]) == list(range(11, 21))
    assert by_label["left"]["n_frames"] == 10 and by_label["left"]["fps"] == pytest.approx(10.0)
    # stop: frames 0 .. 8; nobody was detected in 0-4, which take the first detected frame's landmarks
    assert first_values(reloaded, by_label["stop"]["clip_id"]) == [5, 5, 5, 5, 5, 5, 6, 7, 8]
    assert first_values(reloaded, by_label["come"]["clip_id"]) == list(range(46, 56))
    assert reloaded.info["export"]["skipped"] == dict.fromkeys(reloaded.info["export"]["skipped"], 0)

    widened = export(db, settings, study, tmp_path / "margin", margin_s=0.2)
    left = widened.manifest[widened.manifest["gesture"] == "left"].iloc[0]
    assert first_values(widened, left["clip_id"]) == list(range(9, 23))  # 0.85 .. 2.2 s


def test_hands_the_pipeline_extracted_are_recorded_and_exported_with_their_frames(
        db: Session, settings: Settings, study: Study, tmp_path: Path) -> None:
    """A model that uses hands makes the pipeline extract them: the recording keeps them frame by frame
    (none found where nobody is in view) and both export sources carry the clip's own."""
    from study_app.live.recorder import Recording

    GestureDataset = pytest.importorskip("gesture_model.datasets").GestureDataset
    participant = register(db, study, "P08")
    block = participant.blocks[0]
    stem = recordings.recording_stem(settings, study_id=participant.study_id, participant_id=participant.id,
                                     period=block.period, block_id=block.id)
    recorder = BlockRecorder(stem, {"block_id": block.id, "participant": participant.code}, fps=10.0)
    for index in range(40):
        seen = index >= 5
        hands = np.full((2, 21, 3), index / 100, np.float32)
        found = np.array([seen, seen and index % 2 == 0])
        recorder.write(np.zeros((48, 64, 3), np.uint8), START + index * S // 10,
                       np.full((33, 4), index / 100, np.float32) if seen else None, seen, hands=hands,
                       hands_detected=found)
    recorder.close()
    recording = Recording.load(stem)
    assert recording.hands is not None and recording.hands.shape == (40, 2, 21, 3)
    assert recording.hands[:5].sum() == 0 and not recording.hands_detected[:5].any()  # nobody in view
    assert recording.hands[12, 1, 0, 0] == pytest.approx(0.12)
    assert recording.hands_detected[12].tolist() == [True, True] and recording.hands_detected[13].tolist() == [True, False]

    annotate(db, block, annotator(db, "alice"), [(1.05, 2.0, "left")])
    export(db, settings, study, tmp_path / "out")
    reloaded = GestureDataset.load(tmp_path / "out")
    clip_id = reloaded.manifest.iloc[0]["clip_id"]
    assert reloaded.has_hands
    assert [round(float(v) * 100) for v in reloaded.hands[clip_id][:, 0, 0, 0]] == list(range(11, 21))
    assert reloaded.hands_detected[clip_id][:, 1].tolist() == [i % 2 == 0 for i in range(11, 21)]


def test_unfinished_passes_are_ignored(db: Session, settings: Settings, study: Study, tmp_path: Path) -> None:
    participant = register(db, study, "P01")
    block = participant.blocks[0]
    record_block(settings, participant, block)
    annotate(db, block, annotator(db, "alice"), [(1.0, 2.0, "left")], finished=False)
    assert len(export(db, settings, study, tmp_path / "open")) == 0

    annotate(db, block, annotator(db, "bob"), [(3.0, 4.0, "right")])
    dataset = export(db, settings, study, tmp_path / "one")
    # bob's finished pass alone: his segment as he marked it; alice's open pass is not an annotator yet
    assert list(dataset.manifest["gesture"]) == ["right"]
    assert dataset.info["export"]["blocks"] == {"open_passes_ignored": 1, "with_one_annotator": 1}
    assert len(export(db, settings, study, tmp_path / "alice", annotator="alice")) == 0


def test_several_annotators_give_what_they_agree_on(db: Session, settings: Settings, study: Study,
                                                    tmp_path: Path) -> None:
    participant = register(db, study, "P02")
    block = participant.blocks[0]
    record_block(settings, participant, block)
    annotate(db, block, annotator(db, "alice"), [(1.0, 2.0, "left"), (3.0, 4.0, "stop"), (4.5, 5.0, "yes")])
    # left overlaps alice's (agreed: 1.3 .. 2.0); stop is a yes to bob; his yes only touches hers
    annotate(db, block, annotator(db, "bob"), [(1.3, 2.5, "left"), (3.0, 4.0, "yes"), (5.0, 5.5, "yes")])

    dataset = export(db, settings, study, tmp_path / "agreed")
    assert list(dataset.manifest["gesture"]) == ["left"]
    assert first_values(dataset, dataset.manifest["clip_id"][0]) == list(range(13, 21))
    assert dataset.info["export"]["skipped"]["not_agreed"] == 4  # two segments of each
    assert dataset.info["export"]["blocks"]["with_several_annotators"] == 1

    bob_only = export(db, settings, study, tmp_path / "bob", annotator="bob")
    assert list(bob_only.manifest["gesture"]) == ["left", "yes", "yes"]
    assert bob_only.info["export"]["skipped"]["not_agreed"] == 0
    assert first_values(bob_only, bob_only.manifest["clip_id"][0]) == list(range(13, 26))


@pytest.mark.parametrize(("alice", "bob", "carol", "agreed", "left"), [
    # all three overlap: the time all of them saw it
    ([(0, 10, "a")], [(2, 12, "a")], [(1, 8, "a")], [(2, 8, "a")], 0),
    # pairwise overlapping, but no instant common to all three: no agreement
    ([(0, 4, "a")], [(3, 8, "a")], [(0, 3, "a")], [], 3),
    # bob split the gesture in two: the piece overlapping most is matched, the other is left over
    ([(0, 10, "a")], [(0, 2, "a"), (3, 10, "a")], [(0, 10, "a")], [(3, 10, "a")], 1),
])
def test_agreement_rule(alice: list, bob: list, carol: list, agreed: list, left: int) -> None:
    spans = {1: [Span(*s) for s in alice], 2: [Span(*s) for s in bob], 3: [Span(*s) for s in carol]}
    assert agreed_spans(spans) == ([Span(*s) for s in agreed], left)


def test_excluded_and_deleted_participants_are_left_out(db: Session, settings: Settings, study: Study,
                                                        tmp_path: Path) -> None:
    alice = annotator(db, "alice")
    people = {code: register(db, study, code) for code in ("P01", "P02", "P03")}
    for participant in people.values():
        record_block(settings, participant, participant.blocks[0])
        annotate(db, participant.blocks[0], alice, [(1.0, 2.0, "left")])
    assert sorted(export(db, settings, study, tmp_path / "all").manifest["subject"]) == ["P01", "P02", "P03"]

    studies.exclude_participant(db, participant=people["P02"], reason="did not follow the protocol", actor="t")
    studies.delete_participant(db, settings, participant=people["P03"], actor="t")
    dataset = export(db, settings, study, tmp_path / "kept")
    assert list(dataset.manifest["subject"]) == ["P01"]
    assert dataset.info["export"]["participants_left_out"] == {"excluded": 1, "deleted": 1}
    # the decisions export leaves them out the same way
    decisions = export_gestures(db, settings, study_slug=study.slug, out=tmp_path / "decisions")
    assert decisions.info["export"]["participants_left_out"] == {"excluded": 1, "deleted": 1}


def test_segments_that_cannot_be_cut_are_counted(db: Session, settings: Settings, study: Study,
                                                 tmp_path: Path) -> None:
    participant = register(db, study, "P04")
    first, second = participant.blocks[0], participant.blocks[1]
    record_block(settings, participant, first)  # 0 .. 5.9 s; the second block has no recording
    alice = annotator(db, "alice")
    annotate(db, first, alice, [(10.0, 11.0, "left"),  # after the recording ended
                                (-3.0, -1.0, "left"),  # before it started
                                (5.5, 8.0, "right"),  # partly inside: its recorded part, 5.5 .. 5.9 s
                                (0.0, 0.3, "stop"),  # nobody in view
                                (1.0, 1.1, "yes"),  # two frames
                                (2.0, 3.0, "wave")])  # not a gesture of the vocabulary
    annotate(db, second, alice, [(1.0, 2.0, "come")])
    dataset = export(db, settings, study, tmp_path / "out")
    assert list(dataset.manifest["gesture"]) == ["right"] and list(dataset.manifest["n_frames"]) == [5]
    assert dataset.info["export"]["skipped"] == {"outside_recording": 3, "no_person": 1, "too_short": 1,
                                                 "unknown_label": 1, "not_agreed": 0}
    assert dataset.info["export"]["partly_recorded"] == 1


def test_a_clip_played_as_the_camera_exports_its_annotated_frames(db: Session, settings: Settings, study: Study,
                                                                  tmp_path: Path) -> None:
    """Real MediaPipe on a dataset clip through the live pipeline, recorded as the server records."""
    pytest.importorskip("mediapipe", reason="the live pipeline needs the pose extra (MediaPipe)")
    from live.fixtures import EveryFrameVideo, iri_root_or_skip
    from live.test_pipeline import run_until_ended

    from study_app.live.pipeline import LivePipeline, load_models
    from study_app.live.recorder import Recording

    clip = iri_root_or_skip() / "S1" / "videos" / "left_1_1m_upper.avi"
    participant = register(db, study, "P05")
    block = participant.blocks[0]
    stem = recordings.recording_stem(settings, study_id=study.id, participant_id=participant.id,
                                     period=block.period, block_id=block.id)
    recorder = BlockRecorder(stem, {"block_id": block.id, "participant": participant.code}, fps=20.0)
    run_until_ended(LivePipeline(EveryFrameVideo(clip), models=load_models(None, None), recorder=recorder))
    recording = Recording.load(stem)
    assert len(recording.mono_ns) == 64 and recording.detected[-10:].all()
    # the annotator marks the held pose: the clip's second half
    onset, offset = int(recording.mono_ns[32]), int(recording.mono_ns[63])
    add_pass(db, block, annotator(db, "alice"), [(onset, offset, "left")])
    dataset = export(db, settings, study, tmp_path / "out")
    row = dataset.manifest.iloc[0]
    assert (len(dataset), row["gesture"], row["subject"], row["n_frames"]) == (1, "left", "P05", 32)
    assert np.allclose(dataset.pose[row["clip_id"]], recording.pose[32:64])
    assert row["fps"] == pytest.approx(20.0, rel=0.01)


def test_cli_prints_what_it_wrote_and_refuses_bad_input(db: Session, settings: Settings, study: Study,
                                                        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    from study_app import cli
    from study_app.config import get_settings

    people = [register(db, study, code) for code in ("P01", "P02")]
    alice = annotator(db, "alice")
    for participant, segments in zip(people, ([(1.0, 2.0, "left"), (3.0, 4.0, "left"), (4.5, 5.5, "stop")],
                                              [(1.0, 2.0, "stop"), (20.0, 21.0, "stop")]), strict=True):
        record_block(settings, participant, participant.blocks[0])
        annotate(db, participant.blocks[0], alice, segments)
    studies.exclude_participant(db, participant=register(db, study, "P03"), reason="r", actor="t")
    monkeypatch.setenv("STUDY_APP_DATA_DIR", str(settings.data_dir))
    monkeypatch.setenv("STUDY_APP_DATABASE_URL", settings.resolved_database_url())
    get_settings.cache_clear()
    try:
        out = tmp_path / "ds"
        assert cli.main(["export-gestures", study.slug, str(out), "--from", "annotations"]) == 0
        printed = capsys.readouterr().out
        assert f"4 clips from 2 participants into {out} (from annotations)" in printed
        assert "per label: left 2, stop 2" in printed and "per participant: P01 3, P02 1" in printed
        assert "left out: 1 excluded and 0 deleted participants" in printed
        assert "not written: 1 segments outside any recording of its block" in printed
        assert "written in part" not in printed
        # again into the same dataset folder: allowed (it is rewritten)
        assert cli.main(["export-gestures", study.slug, str(out), "--from", "annotations", "--annotator",
                         "alice", "--margin-s", "0.1"]) == 0
        capsys.readouterr()

        (tmp_path / "notes").mkdir()
        (tmp_path / "notes" / "mine.txt").write_text("not a dataset")
        refusals = [
            (["--from", "annotations", "--pre-s", "1"], "--pre-s and --post-s cut clips around decisions"),
            (["--annotator", "alice"], "--annotator and --margin-s are for --from annotations"),
            (["--from", "annotations", "--annotator", "nobody"], "no account 'nobody'"),
            (["--from", "annotations", "--margin-s", "-1"], "the margin must be between 0 and 10 seconds"),
        ]
        for extra, message in refusals:
            assert cli.main(["export-gestures", study.slug, str(tmp_path / "x"), *extra]) == 2
            err = capsys.readouterr().err.strip()
            assert message in err and "\n" not in err, err
        for target in (tmp_path / "notes", tmp_path / "notes" / "mine.txt"):
            assert cli.main(["export-gestures", study.slug, str(target), "--from", "annotations"]) == 2
            assert "is not a gesture dataset: choose a new folder" in capsys.readouterr().err
        assert (tmp_path / "notes" / "mine.txt").read_text() == "not a dataset"
        assert cli.main(["export-gestures", "no-such-study", str(tmp_path / "y"), "--from", "annotations"]) == 2
        assert "no-such-study" in capsys.readouterr().err
        assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
        with pytest.raises(SystemExit) as refused:
            cli.main(["export-gestures", study.slug, str(tmp_path / "z"), "--from", "tablet"])
        assert refused.value.code == 2
    finally:
        get_settings.cache_clear()
