"""Live pipeline throughput and latency: dataset videos through the whole server pipeline (the app's
live manager, worker thread, MediaPipe Pose, the static gesture model, debouncing, the wizard
runtime's prediction path: event logged, suggestion broadcast) against a bare MediaPipe loop over
the same decoded frames.

Frames are decoded beforehand and fed as fast as the pipeline takes them (the next frame is offered
the moment the worker took the last), so both loops are bound by the same per-frame work and the
ratio shows the pipeline's own overhead. A scripted wizard rejects every suggestion 300 ms after it
appears, and the cool-down is 0, so suggestions come about three times a second (a study's 2 s
cool-down and human decisions give far fewer): latency is from a frame's arrival to its suggestion's
broadcast to the consoles (p50, p99). No console watches, so no preview JPEG is encoded.

    .venv/bin/python benchmarks/live_pipeline.py [--clips 4] [--checkpoint data/models/static.pt]

Prints one JSON line. Target: fps ratio >= 0.9. Needs ../shared/datasets and the pose extra.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import json
import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from study_app.live.sources import FrameSource  # noqa: E402

DECISION_S = 0.3  # the scripted wizard rejects each suggestion this long after it appears
CLIPS = ["left_1_1m_upper", "right_2_4m_full", "stop_1_1m_upper", "attention_2_4m_full", "yes_1_1m_upper",
         "shrug_2_4m_full"]


def datasets_root() -> Path:
    return Path(os.environ.get("STUDY_APP_DATASETS", REPO.parent / "shared" / "datasets")) / "BodyGestureDataset"


def decoded_frames(paths: list[Path]) -> list[np.ndarray]:
    from gesture_model.landmarks import iter_video_frames

    return [rgb for path in paths for _, rgb in iter_video_frames(path)]


def bare_loop(frames: list[np.ndarray]) -> float:
    from gesture_model.landmarks import LandmarkExtractor

    with LandmarkExtractor(mode="tracking") as extractor:
        extractor.process(frames[0])  # graph start-up, not counted (the pipeline's first frame is warm too)
        started = time.perf_counter()
        for rgb in frames:
            extractor.process(rgb)
        return len(frames) / (time.perf_counter() - started)


class FloodSource(FrameSource):
    """Offers the next frame as soon as the worker took the previous one: no drops, no idling."""

    kind = "benchmark"

    def __init__(self, frames: list[np.ndarray]) -> None:
        super().__init__()
        self.frames = frames
        self.first_taken = threading.Event()
        self.finished_at = 0.0
        self._halt = threading.Event()

    def start(self) -> None:
        threading.Thread(target=self._run, daemon=True).start()

    def _run(self) -> None:
        self._push(rgb=self.frames[0])  # warm-up frame
        self.slot.wait_empty(60)
        self.first_taken.set()
        for rgb in self.frames:
            while not self.slot.wait_empty(0.5) and not self._halt.is_set():
                pass
            self._push(rgb=rgb)
        self.slot.wait_empty(5)
        self.ended = True

    def stop(self) -> None:
        self._halt.set()
        super().stop()


def train_checkpoint(folder: Path) -> Path:
    from gesture_model.checkpoint import save_checkpoint
    from gesture_model.datasets import import_iri
    from gesture_model.presets import get_preset
    from gesture_model.train import train_model

    dataset = import_iri(datasets_root(), folder / "iri", hands="no", progress=False, subjects=["S1", "S2", "S3"])
    preset = get_preset("static", "paper")
    preset = dataclasses.replace(preset, train=dataclasses.replace(preset.train, max_epochs=80, inner_folds=2))
    checkpoint = train_model(dataset, "static", preset).to_checkpoint()
    checkpoint["torch_version"] = str(checkpoint["torch_version"])  # see tests/live/fixtures.py
    return save_checkpoint(checkpoint, folder / "static.pt")


def pipeline_run(frames: list[np.ndarray], checkpoint: Path, workdir: Path) -> dict[str, Any]:
    from fastapi.testclient import TestClient

    from study_app.auth.service import create_experimenter
    from study_app.config import Settings
    from study_app.main import create_app
    from study_app.migrate import upgrade
    from study_app.studies import service as studies
    from study_app.wizard import service as wizard_service

    url = f"sqlite:///{workdir / 'bench.sqlite3'}"
    upgrade(url)
    settings = Settings(data_dir=workdir / "data", database_url=url, secret_key="bench", enable_viser=False,
                        robot_time_scale=50.0, gesture_static_checkpoint=checkpoint, live_hold_frames=1,
                        live_cooldown_s=0.0, live_min_confidence=0.0, live_record=False)
    app = create_app(settings)
    with app.state.session_factory() as db:
        create_experimenter(db, username="bench", password="bench-password-123", role="admin")
        study = studies.create_study(db, design=studies.load_preset("paper"), actor="bench")
        block_id = studies.register_participant(db, study=study, actor="bench").blocks[0].id
    with TestClient(app) as client:
        runtime, manager = app.state.wizard, app.state.live

        async def begin(source: FloodSource) -> None:
            await runtime.bus.transact(lambda db: wizard_service.start_block(db, block_id=block_id, actor="bench"))
            await runtime.context(block_id, refresh=True)

            async def decide_later(pid: str) -> None:
                await asyncio.sleep(DECISION_S)
                with contextlib.suppress(Exception):  # superseded meanwhile
                    await runtime.decide(block_id, pid, "reject", actor="bench")

            def reject(message: dict[str, Any]) -> None:  # the scripted wizard
                if message.get("type") == "prediction.received":
                    asyncio.get_running_loop().create_task(decide_later(message["payload"]["id"]))
            runtime.bus.subscribe(reject)
            await manager.start_session(block_id, "benchmark", actor="bench", source=source)

        portal = client.portal
        if portal is None:
            raise RuntimeError("the test client runs no event loop portal outside its context")
        source = FloodSource(frames)
        portal.call(begin, source)
        source.first_taken.wait(60)
        started = time.perf_counter()
        while not source.ended:
            time.sleep(0.005)
        session = manager.sessions[block_id]
        processed = session.pipeline.stats.processed - 1  # without the warm-up frame
        elapsed = time.perf_counter() - started
        time.sleep(0.3)
        latencies = sorted(session.latencies_ms)
        portal.call(lambda: manager.stop(block_id, actor="bench"))
    return {"fps": processed / elapsed, "frames": processed, "dropped": source.slot.dropped,
            "latencies": latencies}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", type=int, default=4, help="dataset clips of S1 to play (default 4)")
    parser.add_argument("--checkpoint", type=Path, help="static checkpoint (default: train a tiny one)")
    args = parser.parse_args()
    root = datasets_root()
    if not root.is_dir():
        raise SystemExit(f"dataset not found at {root}")
    frames = decoded_frames([root / "S1" / "videos" / f"{name}.avi" for name in CLIPS[: args.clips]])
    with tempfile.TemporaryDirectory() as tmp:
        workdir = Path(tmp)
        checkpoint = args.checkpoint or train_checkpoint(workdir)
        # Bare loop before and after: this shared 2-core machine's speed drifts between runs.
        bare_before = bare_loop(frames)
        run = pipeline_run(frames, checkpoint, workdir)
        bare_fps = (bare_before + bare_loop(frames)) / 2
    latencies = run["latencies"]

    def pct(q: float) -> float | None:
        return round(latencies[min(len(latencies) - 1, int(q * len(latencies)))], 2) if latencies else None

    print(json.dumps({
        "benchmark": "live_pipeline", "frames": len(frames), "bare_mediapipe_fps": round(bare_fps, 2),
        "pipeline_fps": round(run["fps"], 2), "ratio": round(run["fps"] / bare_fps, 3), "target_ratio": 0.9,
        "pipeline_frames": run["frames"], "dropped": run["dropped"], "suggestions": len(latencies),
        "latency_ms_p50": pct(0.5), "latency_ms_p99": pct(0.99),
        "latency_ms_mean": round(statistics.fmean(latencies), 2) if latencies else None,
    }))


if __name__ == "__main__":
    main()
