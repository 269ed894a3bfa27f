"""The views the service runs, started from its settings: the live 3D scene (viser) and the
session's rerun recording, each in a thread of its own that reads what the loops already have
and is told of events by the bus; both stop when the runtime's stack closes."""

from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING, Protocol

from robot.kinematics import FR3Kinematics

if TYPE_CHECKING:  # annotations only
    from app.service.events import EventBus
    from app.service.settings import Settings
    from app.views.recording import SessionRecording
    from app.views.scene import Scene3D
    from app.views.snapshot import SceneSources


class _View(Protocol):
    def start(self) -> None: ...
    def stop(self) -> None: ...
    def on_event(self, kind: str, data: object) -> None: ...


def start_views(
    s: Settings,
    sources: SceneSources,
    session_id: int,
    events: EventBus,
    stack: contextlib.ExitStack,
) -> tuple[Scene3D | None, SessionRecording | None]:
    """Start the scene (``s.scene``) and the recording (``s.record``); each is stopped and
    unsubscribed when ``stack`` closes."""
    scene = recording = None
    if s.scene:
        from app.views.scene import Scene3D

        scene = Scene3D(
            FR3Kinematics(), sources, host=s.scene_host, port=s.scene_port, hz=s.scene_hz
        )
        _run(scene, events, stack)
    if s.record:
        from app.views.quota import Quota
        from app.views.recording import SessionRecording
        from app.views.rerun_log import session_file

        recording = SessionRecording(
            session_file(s.recordings_dir, session_id, cell=s.cell_id),  # if the disk allows
            FR3Kinematics(),
            sources,
            hz=s.record_hz,
            image_hz=s.record_images_hz,
            depth_hz=s.record_depth_hz,
            quota=Quota.of(s),
            name=f"serve {s.cell_id}",  # the viewer's name for it: which cell recorded it
        )
        _run(recording, events, stack)
    return scene, recording


def _run(view: _View, events: EventBus, stack: contextlib.ExitStack) -> None:
    view.start()
    stack.callback(view.stop)
    events.listen(view.on_event)
    stack.callback(events.unlisten, view.on_event)
