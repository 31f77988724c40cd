"""The human steering console: live camera image, click-to-point, command box, run / pause / step /
reset.

A thin ipywidgets + ipyevents front end on `ConsoleSession` (all logic lives there).
The image is shown upscaled; ipyevents reports clicks in natural-image pixels, turned
into the 0..255 command frame. "run" starts a coroutine on the kernel's own event loop
that runs a short burst of steps, then sleeps: stepping and rendering stay on the
kernel's main thread (EGL contexts are thread-bound) and the kernel keeps answering
clicks and buttons between bursts. (An ``ipywidgets.Play`` timer looked simpler, but its
ticks are throttled by the front end and reached the kernel in bunches.) A meshcat 3-D
view can sit beside the image.

Taught in notebook 04_steering_by_hand.
"""

from __future__ import annotations

import asyncio
import io

import ipywidgets as widgets
import numpy as np
from ipyevents import Event
from PIL import Image

from steerlab.control.console_logic import ConsoleSession, mark_points


def png_bytes(image: np.ndarray, size: int) -> bytes:
    """``image`` (H, W, 3) uint8 upscaled (nearest) to ``size`` x ``size`` pixels, as PNG bytes."""
    buf = io.BytesIO()
    Image.fromarray(np.asarray(image, dtype=np.uint8)).resize((size, size), Image.NEAREST).save(
        buf, format="PNG"
    )
    return buf.getvalue()


class SteeringConsole:
    """Steer ``policy`` in ``env`` by hand; ``console.widget`` is what a notebook displays.

    size: side of the shown image (px). burst: control steps per burst while running;
    interval_ms: pause after each burst (with ``burst=1``, 200 ms is about real time at
    5 Hz). meshcat: add a live 3-D view.
    """

    def __init__(
        self,
        env,
        policy,
        seed: int = 0,
        layout=None,
        size: int = 384,
        min_gap: int = 10,
        burst: int = 1,
        interval_ms: int = 200,
        meshcat: bool = False,
    ):
        if int(size) < 64:
            raise ValueError(f"SteeringConsole: size must be at least 64 px, got {size}")
        self.session = ConsoleSession(env, policy, seed=seed, layout=layout, min_gap=min_gap)
        self.size, self.burst, self.interval = int(size), int(burst), int(interval_ms) / 1000
        self._runner: asyncio.Task | None = None
        self.image = widgets.Image(format="png", width=self.size, height=self.size)
        self.image.add_class("steerlab-camera")
        self.clicks = Event(source=self.image, watched_events=["click"])
        self.clicks.on_dom_event(self.on_click)
        self.text = widgets.Text(
            placeholder="e.g. grasp the carrot at <p>",
            description="command",
            layout=widgets.Layout(width=f"{self.size + 120}px"),
        )
        self.text.add_class("steerlab-command")
        self.text.observe(lambda change: self.session.set_draft(change["new"]), "value")
        self.buttons = {
            name: widgets.Button(description=name, layout=widgets.Layout(width="80px"))
            for name in ("send", "run", "pause", "step 2 s", "reset")
        }
        self.buttons["send"].on_click(lambda _: self.send())
        self.buttons["run"].on_click(lambda _: self.run())
        self.buttons["pause"].on_click(lambda _: self.pause())
        self.buttons["step 2 s"].on_click(lambda _: self.advance(self.session.min_gap))
        self.buttons["reset"].on_click(lambda _: self.reset())
        self.status = widgets.Label()
        self.status.add_class("steerlab-status")
        self.message = widgets.Label()
        self.message.add_class("steerlab-message")
        self.viewer = None
        side = []
        if meshcat:
            from IPython.display import display

            from steerlab.viz import MeshcatViewer

            self.viewer = MeshcatViewer(env.model, env.data)
            self.viewer.update(env.data)
            view = widgets.Output(layout=widgets.Layout(width="420px"))
            with view:
                display(self.viewer.show(height=self.size))
            side = [view]
        controls = widgets.HBox(list(self.buttons.values()))
        self.widget = widgets.VBox(
            [widgets.HBox([self.image, *side]), self.text, controls, self.status, self.message]
        )
        self.refresh()

    # ------------------------------------------------------------------ actions (also callable from
    # Python)
    def on_click(self, event: dict) -> None:
        """ipyevents click handler: ``dataX``/``dataY`` are natural-image pixels of the PNG."""
        self.session.click(
            float(event.get("dataX", -1)), float(event.get("dataY", -1)), self.size, self.size
        )
        self.text.value = self.session.draft
        self.refresh()

    def send(self) -> bool:
        """Send the command box; a refused command keeps the robot on its last one."""
        self.session.set_draft(self.text.value)
        ok = self.session.submit()
        if ok:
            self.text.value = ""
            self.session.set_draft("")
        self.refresh()
        return ok

    def advance(self, n: int) -> int:
        """Run ``n`` control steps now."""
        ran = self.session.step(n)
        self.refresh()
        return ran

    @property
    def running(self) -> bool:
        return self._runner is not None and not self._runner.done()

    def run(self) -> asyncio.Task:
        """Step in bursts on the kernel's event loop until paused or the episode ends."""
        if not self.running:
            self._runner = asyncio.get_event_loop().create_task(self.play())
        return self._runner

    async def play(self) -> None:
        """The running loop: a burst, then a pause in which the kernel handles clicks."""
        while not self.session.done:
            self.advance(self.burst)
            await asyncio.sleep(self.interval)

    def pause(self) -> None:
        if self.running:
            self._runner.cancel()
        self._runner = None

    def reset(self) -> None:
        self.pause()
        self.session.reset()
        self.text.value = ""
        self.refresh()

    def refresh(self) -> None:
        """Redraw the image (with the clicked points) and the status lines."""
        s = self.session
        if self.viewer is not None:
            self.viewer.update(s.env.data)
        self.image.value = png_bytes(mark_points(s.obs["image"], s.points), self.size)
        self.status.value = s.status()
        self.message.value = s.message

    def close(self) -> None:
        """Stop running and the meshcat server."""
        self.pause()
        if self.viewer is not None:
            self.viewer.close()
            self.viewer = None

    def _ipython_display_(self):
        from IPython.display import display

        display(self.widget)
