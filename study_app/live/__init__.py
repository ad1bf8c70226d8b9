"""Model-assisted wizarding, live: a camera watches the participant, MediaPipe Pose finds their body,
the gesture model proposes the gesture it sees, and the wizard accepts or overrides it in the console.

sources   camera sources (browser page over a WebSocket, OpenCV camera, video file at its frame rate)
pipeline  worker thread: latest frame -> landmarks -> GesturePredictor -> debounced suggestions
recorder  each block's video and landmarks, with frame times on the event log's clock
manager   the per-process live sessions (one per block), models loaded once, preview fan-out
export    `study-app export-gestures`: recorded blocks -> a gesture_model dataset
(recordings' paths and deletion: study_app.recordings, a leaf module the studies domain uses too)
"""
