"""Augmentation of training samples: random crops of dynamic clips, time warps, geometry (a turn of the
body frame, body proportions, motion amplitude), hand dropout and distance (landmark noise and missed
hands as measured at 6 m), all drawn from one seeded generator.

Mirroring and fixed speeds are precomputed variants of each clip (see :mod:`gesture_model.samples`);
what is here is drawn anew for every batch.

Distance: :func:`measure_distance` measures, on the training subjects' held poses, how much each group
of landmarks jitters from frame to frame at each camera distance (in the features' own units) and how
often each hand is found; :class:`DistanceAugmentation` turns a 1 m or 4 m training sample into one
that looks as if it were filmed at 6 m: Gaussian noise that brings each group's jitter up to the 6 m
level, and hands hidden (as the features mark a missed hand) so that the hand-detection rate falls to
the 6 m rate.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import torch

from gesture_model.datasets import Clip
from gesture_model.features import (
    UPPER_BODY,
    FeatureSpec,
    evenly_spaced,
    fill_hand_gaps,
    hand_feature_slices,
    hand_shape,
    normalized_pose,
    resample,
    sequence_pose_slices,
)
from gesture_model.presets import TrainConfig

# Landmark groups whose jitter is measured and imitated. Pose landmarks by MediaPipe index ("wrists"
# includes the pose model's own pinky, index and thumb points, which sit on the wrist at 4-6 m);
# "hands" are the hand model's 21 landmarks of each hand, relative to its wrist in hand sizes.
POSE_GROUPS: dict[str, tuple[int, ...]] = {
    "face": tuple(range(11)),
    "arms": (11, 12, 13, 14),
    "wrists": tuple(range(15, 23)),
    "hips": (23, 24),
}
HANDS = "hands"
GROUPS: tuple[str, ...] = (*POSE_GROUPS, HANDS)
HELD_FRAMES = 12  # the last frames of a static clip: the pose is held there and hands were extracted


@dataclass(frozen=True)
class DistanceStats:
    """Measured per camera distance (metres): the frame-to-frame noise of each landmark group (standard
    deviation per axis x, y, z, in the features' units), and the share of frames each hand is found in.

    ``noise[d][group]`` is the per-frame noise: the root mean square of the change between consecutive
    frames of a held pose divided by sqrt(2) (two independent errors make one difference).
    ``hand_rate[d]`` is the detection share of the held frames (static clips) and ``hand_rate_moving[d]``
    of the frames of the dynamic clips after short gaps are bridged (what a dynamic model sees)."""

    noise: dict[int, dict[str, tuple[float, float, float]]]
    hand_rate: dict[int, float]
    hand_rate_moving: dict[int, float]
    clips: dict[int, int]
    # the same from the median absolute change (1.4826 MAD / sqrt(2)): the typical frame, without the
    # occasional jumps that dominate the RMS (reported beside it, not used by the augmentation)
    noise_typical: dict[int, dict[str, tuple[float, float, float]]] = field(default_factory=dict)

    def distances(self) -> list[int]:
        return sorted(self.noise)

    def to_dict(self) -> dict[str, Any]:
        return {f"{d}m": {"clips": self.clips[d], "hand_rate_held": round(self.hand_rate[d], 4),
                          "hand_rate_moving": round(self.hand_rate_moving.get(d, float("nan")), 4),
                          **{g: [round(v, 5) for v in self.noise[d][g]] for g in GROUPS},
                          "typical": {g: [round(v, 5) for v in self.noise_typical.get(d, {}).get(g, ())]
                                      for g in GROUPS}}
                for d in self.distances()}


def _steps(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """The consecutive-frame changes ``(K, 3)`` of ``values`` (T, N, 3) where both frames are ``valid`` (T, N)."""
    both = valid[1:] & valid[:-1]
    return np.diff(values, axis=0)[both]


def measure_distance(static_clips: Sequence[Clip], dynamic_clips: Sequence[Clip] = (), *,
                     spec: FeatureSpec | None = None, held_frames: int = HELD_FRAMES,
                     hand_gap_s: float = 0.4) -> DistanceStats:
    """What camera distance does to the landmarks a model sees, measured on held poses: the last
    ``held_frames`` frames of each static clip (the gesture is held there, and the importer extracted
    hands on exactly those frames, each on its own). Pose landmarks are in shoulder widths about the
    mid-shoulder point (:func:`normalized_pose`), hand landmarks relative to their wrist in hand sizes
    (:func:`hand_shape`), as the features have them. ``dynamic_clips`` give the moving hand-detection
    rate (short gaps bridged as the dynamic features do). Raises ValueError without static clips."""
    if not static_clips:
        raise ValueError("measuring distance needs static clips (held poses)")
    spec = spec or FeatureSpec(kind="normalized", landmarks=UPPER_BODY, hands=True)
    body = replace(spec, kind="normalized", landmarks=UPPER_BODY, hands=True, hand_features="landmarks")
    steps: dict[int, dict[str, list[np.ndarray]]] = {}
    found: dict[int, list[float]] = {}
    clips: dict[int, int] = {}
    for clip in static_clips:
        distance = int(clip.meta["distance_m"])
        pose = clip.pose[-held_frames:]
        if len(pose) < 2:
            continue
        group_steps = steps.setdefault(distance, {g: [] for g in GROUPS})
        clips[distance] = clips.get(distance, 0) + 1
        xyz = normalized_pose(pose, body, per_sequence_scale=True)
        for group, members in POSE_GROUPS.items():
            group_steps[group].append(_steps(xyz[:, list(members)], np.ones((len(xyz), len(members)), bool)))
        if clip.hands is None or clip.hands_detected is None:
            continue
        hands = clip.hands[-held_frames:]
        detected = clip.hands_detected[-held_frames:].astype(bool) & np.isfinite(hands).all(axis=(-1, -2))
        found.setdefault(distance, []).extend(detected.reshape(-1).astype(float))
        shape = hand_shape(np.nan_to_num(hands), detected, body).reshape(len(hands), 2, -1)
        # Drop each hand's flag and its wrist (always 0 relative to itself): 20 landmarks x 3 per hand.
        shape = shape[..., :-1].reshape(len(hands), 2, -1, 3)[:, :, 1:]
        valid = np.repeat(detected[:, :, None], shape.shape[2], axis=2).reshape(len(hands), -1)
        group_steps[HANDS].append(_steps(shape.reshape(len(hands), -1, 3), valid))
    pooled = {d: {g: np.concatenate(v) if v else np.zeros((0, 3)) for g, v in groups.items()}
              for d, groups in steps.items()}

    def per_axis(values: np.ndarray, typical: bool) -> tuple[float, float, float]:
        if not len(values):
            return (0.0, 0.0, 0.0)
        spread = 1.4826 * np.median(np.abs(values), axis=0) if typical else np.sqrt((values**2).mean(axis=0))
        return tuple(float(v) / float(np.sqrt(2.0)) for v in spread)  # type: ignore[return-value]

    noise = {d: {g: per_axis(v, False) for g, v in groups.items()} for d, groups in pooled.items()}
    typical = {d: {g: per_axis(v, True) for g, v in groups.items()} for d, groups in pooled.items()}
    moving: dict[int, list[float]] = {}
    for clip in dynamic_clips:
        if clip.hands is None or clip.hands_detected is None:
            continue
        detected = clip.hands_detected.astype(bool) & np.isfinite(clip.hands).all(axis=(-1, -2))
        _, bridged = fill_hand_gaps(clip.hands, detected, clip.timestamps, hand_gap_s)
        on_grid = resample(bridged.astype(np.float32), clip.timestamps, spec.rate_hz) > 0.5
        moving.setdefault(int(clip.meta["distance_m"]), []).extend(on_grid.reshape(-1).astype(float))
    return DistanceStats(
        noise=noise,
        hand_rate={d: float(np.mean(found.get(d, [0.0]))) for d in pooled},
        hand_rate_moving={d: float(np.mean(v)) for d, v in moving.items()},
        clips=clips,
        noise_typical=typical,
    )


@dataclass(frozen=True)
class DistanceAugmentation:
    """Make training samples filmed at ``source`` metres look as if filmed at ``target`` (the farthest
    measured distance): for each source distance, the extra noise sd per group and axis,
    sqrt(sd_target^2 - sd_source^2) times ``strength``, and the probability of hiding a found hand,
    1 - rate_target / rate_source (times ``strength``, at most 1). ``share``: the probability that a
    training sample (a static frame, a dynamic crop) is turned into a far one at all."""

    extra_noise: dict[int, dict[str, tuple[float, float, float]]]
    hide_hand: dict[int, float]
    strength: float = 1.0
    share: float = 0.5
    target: int = 6

    @classmethod
    def from_stats(cls, stats: DistanceStats, *, strength: float = 1.0, share: float = 0.5,
                   moving: bool = False) -> DistanceAugmentation:
        if strength < 0 or not 0 <= share <= 1:
            raise ValueError("distance augmentation needs strength >= 0 and share in [0, 1]")
        target = max(stats.distances())
        rates = stats.hand_rate_moving if moving and stats.hand_rate_moving else stats.hand_rate
        extra, hide = {}, {}
        for source in stats.distances():
            if source >= target:
                continue
            extra[source] = {g: tuple(strength * float(np.sqrt(max(t * t - s * s, 0.0)))
                                      for t, s in zip(stats.noise[target][g], stats.noise[source][g], strict=True))
                             for g in GROUPS}
            ratio = rates.get(target, 0.0) / rates[source] if rates.get(source, 0.0) > 0 else 1.0
            hide[source] = float(min(1.0, strength * max(0.0, 1.0 - ratio)))
        return cls(extra_noise=extra, hide_hand=hide, strength=strength, share=share, target=target)


class Augmenter:
    """The random augmentation of one training run: ``config``'s settings for ``spec``'s inputs."""

    def __init__(self, config: TrainConfig, spec: FeatureSpec, rng: np.random.Generator,
                 distance: DistanceAugmentation | None = None) -> None:
        self.config = config
        self.spec = spec
        self.rng = rng
        self.hand_slices = hand_feature_slices(spec)
        self.pose_slices = sequence_pose_slices(spec) if spec.kind == "normalized" else None
        # Strength 0 draws nothing: a run without it consumes the generator exactly as before.
        self.distance = distance if distance is not None and distance.strength > 0 and distance.share > 0 else None
        self._noise_columns = self._distance_columns() if self.distance is not None else {}

    def _distance_columns(self) -> dict[int, dict[str, np.ndarray]]:
        """Per source distance, the noise sd of every column of the body-frame landmarks ``(L * 3,)``
        and of one hand block's landmark values ``(63,)`` (its wrist and flag get none)."""
        assert self.distance is not None
        if self.spec.kind != "normalized":
            raise ValueError("distance augmentation needs normalized features")
        group_of = {index: group for group, members in POSE_GROUPS.items() for index in members}
        columns = {}
        for source, extra in self.distance.extra_noise.items():
            pose = np.array([extra[group_of[i]] for i in self.spec.landmarks], np.float32).reshape(-1)
            hand = np.tile(np.asarray(extra[HANDS], np.float32), (21, 1))
            hand[0] = 0.0
            columns[source] = {"pose": pose, "hand": hand.reshape(-1)}
        return columns

    def _far(self, distances: np.ndarray) -> np.ndarray:
        """Which samples become far ones: a near source distance, and drawn with ``share``."""
        assert self.distance is not None
        near = np.isin(distances, list(self.distance.extra_noise))
        return near & (self.rng.random(len(distances)) < self.distance.share)

    def _hand_blocks(self) -> list[tuple[slice, int]]:
        if self.spec.hand_features != "landmarks":
            return []
        return [(block, block.stop - 1) for block in self.hand_slices]

    def imitate_distance(self, x: torch.Tensor, distances: np.ndarray) -> torch.Tensor:
        """Static frames ``(B, D)`` of clips at ``distances`` (B,) metres: a ``share`` of the near ones
        get the extra landmark noise of the far distance and lose each found hand with the hide
        probability (values and flag zeroed, as an undetected hand). ``x`` itself is left alone."""
        if self.distance is None:
            return x
        distances = np.asarray(distances)
        far = self._far(distances)
        if not far.any():
            return x
        out = x.numpy().copy()
        pose_width = len(self.spec.landmarks) * 3
        for source, columns in self._noise_columns.items():
            rows = np.flatnonzero(far & (distances == source))
            if not len(rows):
                continue
            out[rows, :pose_width] += self.rng.standard_normal((len(rows), pose_width)).astype(np.float32) * columns["pose"]
            for block, flag in self._hand_blocks():
                found = rows[out[rows, flag] > 0.5]
                values = slice(block.start, flag)
                out[found, values] += (self.rng.standard_normal((len(found), flag - block.start)).astype(np.float32)
                                       * columns["hand"])
                hidden = found[self.rng.random(len(found)) < self.distance.hide_hand[source]]
                out[hidden, block] = 0.0
        return torch.from_numpy(out)

    def imitate_distance_sequences(self, batch: np.ndarray, mask: np.ndarray, distances: np.ndarray) -> np.ndarray:
        """Padded crops ``(B, T, D)`` of clips at ``distances``: as :meth:`imitate_distance`, per step
        (velocities get the noise's own change per step, so they stay derivatives); a hidden hand is
        hidden for the whole crop (at 6 m hands are lost for longer than the bridged gaps)."""
        if self.distance is None:
            return batch
        distances = np.asarray(distances)
        far = self._far(distances)
        if not far.any():
            return batch
        out = batch.copy()
        position, velocity = self.pose_slices if self.pose_slices is not None else (slice(0, 0), None)
        width = position.stop - position.start
        steps = batch.shape[1]
        for source, columns in self._noise_columns.items():
            rows = np.flatnonzero(far & (distances == source))
            if not len(rows):
                continue
            noise = self.rng.standard_normal((len(rows), steps, width)).astype(np.float32) * columns["pose"]
            noise *= mask[rows][..., None]
            out[rows, :, position] += noise
            if velocity is not None:
                change = np.diff(noise, axis=1, prepend=noise[:, :1]) * np.float32(self.spec.rate_hz)
                out[rows, :, velocity] += change * mask[rows][..., None]
            for block, flag in self._hand_blocks():
                found = out[rows, :, flag] > 0.5
                values = slice(block.start, flag)
                hand_noise = (self.rng.standard_normal((len(rows), steps, flag - block.start)).astype(np.float32)
                              * columns["hand"])
                out[rows, :, values] += hand_noise * found[..., None]
                hidden = rows[self.rng.random(len(rows)) < self.distance.hide_hand[source]]
                out[hidden, :, block] = 0.0
        return out

    def drop_hands(self, x: torch.Tensor) -> torch.Tensor:
        """Static frames ``(B, D)``: each hand's features zeroed with probability ``hand_dropout`` (as if
        the hand detector had missed it); ``x`` itself is left alone."""
        if not (self.config.hand_dropout and self.hand_slices):
            return x
        x = x.clone()
        for block in self.hand_slices:
            drop = torch.from_numpy(self.rng.random(len(x)) < self.config.hand_dropout)
            x[drop, block] = 0.0
        return x

    def crop(self, sequence: np.ndarray) -> np.ndarray:
        spec = self.spec
        min_steps = int(round(self.config.min_window_s * spec.rate_hz))
        max_steps = int(round(self.config.max_window_s * spec.rate_hz)) or len(sequence)
        if min_steps and len(sequence) > min_steps:
            length = int(self.rng.integers(min_steps, min(max_steps, len(sequence)) + 1))
            start = int(self.rng.integers(0, len(sequence) - length + 1))
            sequence = sequence[start : start + length]
        if spec.sequence_steps:
            return evenly_spaced(sequence, spec.sequence_steps).reshape(-1)
        return sequence

    def time_warp(self, batch: np.ndarray, lengths: np.ndarray) -> np.ndarray:
        """Resample each padded crop ``(B, T, D)`` of ``lengths`` steps along a random smooth monotone
        time axis (people speed up and slow down within a gesture); velocities are scaled by the local
        speed so that they stay derivatives. Padding steps come out as copies of valid steps."""
        count, steps = batch.shape[:2]
        last = np.maximum(lengths - 1, 1).astype(np.float64)[:, None]
        knots = 1.0 + self.config.time_warp * self.rng.uniform(-1.0, 1.0, size=(count, 4))
        # The local speed: linear between four knots spread over each crop.
        u = np.minimum(3.0 * np.arange(steps - 1)[None, :] / np.maximum(last - 1, 1), 3.0)
        knot = np.minimum(np.floor(u).astype(np.intp), 2)
        frac = u - knot
        rows = np.arange(count)[:, None]
        rate = knots[rows, knot] * (1 - frac) + knots[rows, knot + 1] * frac
        rate[np.arange(steps - 1)[None, :] >= last] = 0.0
        positions = np.concatenate([np.zeros((count, 1)), np.cumsum(rate, axis=1)], axis=1)
        positions *= last / np.maximum(positions[rows[:, 0], lengths - 1][:, None], 1e-9)
        positions = np.minimum(positions, last)
        low = np.minimum(np.floor(positions).astype(np.intp), np.maximum(lengths - 2, 0)[:, None])
        share = (positions - low)[..., None].astype(np.float32)
        out = (1 - share) * batch[rows, low] + share * batch[rows, np.minimum(low + 1, steps - 1)]
        if self.pose_slices is not None and self.pose_slices[1] is not None:
            # Local speed: central differences, one-sided at each crop's first and last step.
            step = np.diff(positions, axis=1)
            before = np.concatenate([step[:, :1], step], axis=1)
            after = np.concatenate([step, step[:, -1:]], axis=1)
            index = np.arange(steps)[None, :]
            local = np.where(index == 0, after, np.where(index >= lengths[:, None] - 1, before, 0.5 * (before + after)))
            out[..., self.pose_slices[1]] *= local.astype(np.float32)[..., None]
        return out.astype(np.float32)

    def geometry(self, batch: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Rotation about the vertical axis, body proportions and motion amplitude of each padded crop
        ``(B, T, D)``, applied to the body-frame landmarks and (being linear) to their velocities alike."""
        config = self.config
        assert self.pose_slices is not None
        position_slice, velocity_slice = self.pose_slices
        count, steps = batch.shape[:2]
        out = batch.copy()
        xyz = out[..., position_slice].reshape(count, steps, -1, 3)
        weights = mask.astype(np.float32)[:, :, None, None]
        mean = (xyz * weights).sum(axis=1, keepdims=True) / np.maximum(weights.sum(axis=1, keepdims=True), 1.0)
        amplitude = np.asarray(1.0 + config.amplitude_jitter * self.rng.uniform(-1.0, 1.0, size=count), np.float32)
        angle = np.deg2rad(config.rotate_deg * self.rng.uniform(-1.0, 1.0, size=count))
        cos, sin = np.cos(angle), np.sin(angle)
        zero, one = np.zeros(count), np.ones(count)
        # x right, y down, z towards the camera: a turn about y mixes x and z.
        transform = np.stack([np.stack([cos, zero, sin], 1), np.stack([zero, one, zero], 1),
                              np.stack([-sin, zero, cos], 1)], 1)
        transform = transform * (1.0 + config.scale_jitter * self.rng.uniform(-1.0, 1.0, size=(count, 1, 3)))
        transform = transform.astype(np.float32)[:, None]  # (B, 1, 3, 3), applied to row vectors
        scaled = mean + amplitude[:, None, None, None] * (xyz - mean)
        out[..., position_slice] = (scaled @ transform).reshape(count, steps, -1)
        if velocity_slice is not None:
            velocity = out[..., velocity_slice].reshape(count, steps, -1, 3)
            out[..., velocity_slice] = (amplitude[:, None, None, None] * velocity @ transform).reshape(count, steps, -1)
        return out

    def augment(self, batch: np.ndarray, mask: np.ndarray, distances: np.ndarray | None = None) -> np.ndarray:
        """Time warp and geometry augmentation of padded crops ``(B, T, D)``, distance (with the clips'
        ``distances``), then hand dropout for whole crops (as if the hand detector had failed throughout)."""
        config = self.config
        if config.time_warp and batch.shape[1] > 3:
            batch = self.time_warp(batch, mask.sum(axis=1))
        if self.pose_slices is not None and (config.rotate_deg or config.scale_jitter or config.amplitude_jitter):
            batch = self.geometry(batch, mask)
        if distances is not None:
            batch = self.imitate_distance_sequences(batch, mask, distances)
        if config.hand_dropout and self.hand_slices:
            for block in self.hand_slices:
                batch[self.rng.random(len(batch)) < config.hand_dropout, :, block] = 0.0
        return batch
