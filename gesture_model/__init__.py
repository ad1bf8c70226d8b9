"""Body-gesture recognition for the study platform: the seed paper's classifier and better ones.

Modules (import what you need; this package imports nothing heavy on its own):

* ``landmarks``: MediaPipe Pose / Holistic on images and videos (extra ``pose``).
* ``iri``: the restricted unpickler for the upstream BodyGestureDataset landmark files.
* ``datasets``: the project's dataset format; ``import_iri`` and ``extract_videos``.
* ``features``, ``models``: feature specs and networks.
* ``presets``: ``TrainConfig``, ``Preset`` and the presets ``paper`` and ``best`` as data.
* ``samples``, ``augmentation``: training data from clips; random augmentation.
* ``calibration``: temperature, rejection threshold, motion gate.
* ``train``: the trainer, nested epoch selection, ``train_model``.
* ``evaluate``: metrics, leave-one-subject-out, confusion CSV/PNG.
* ``checkpoint``, ``predict``: single-file checkpoints; ``GesturePredictor`` and ``StreamingPredictor``
  (NumPy and PyTorch only).
* ``cli``: the ``gesture-model`` command.
"""
