"""Frames of an episode: the scene image (or a plain plaza), agents by class, robot, goal, path, plan,
forecasts (alpha by probability), contacts, and a legend.

``FrameRenderer(scene).draw(world, forecast)`` returns an RGB uint8 frame of a live world;
``record_frames(rec, scene, arrays)`` the frames of a recorded episode (no re-simulation). The
background and the legend are drawn once per renderer, so a frame costs a copy and a few primitives.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from testbed.control.base import Forecast
from testbed.world.scene import Scene

# BGR (OpenCV); frames are converted to RGB on return.
CLASS_COLOURS_BGR: dict[str, tuple[int, int, int]] = {
    "Pedestrian": (0, 140, 255), "Biker": (230, 110, 20), "Skater": (200, 0, 200),
    "Cart": (150, 150, 0), "Car": (40, 40, 220), "Bus": (30, 30, 140),
}
ROBOT_BGR = (40, 170, 40)
GOAL_BGR = (0, 110, 0)
PATH_BGR = (20, 120, 20)
FORECAST_BGR = (170, 40, 160)
REACTING_BGR = (0, 230, 255)
PANEL_PX, PANEL_TEXT_PX = 170, 116  # the side panel's width; its legend starts below the time and contact lines
PLAN_BGR = (255, 200, 0)
CONTACT_BGR = (0, 0, 255)
CONTACT_OTHER_BGR = (0, 200, 255)


@dataclass(frozen=True)
class RenderConfig:
    """Attributes:
        max_side_px: the frame's longer side (the scene is scaled to it, up or down).
        grid_m: grid spacing drawn on a plain plaza (0: none).
        obstacle_outline: draw the obstacle polygons (thin grey) over SDD images.
        alpha_levels: forecast modes are blended in this many opacity levels (by probability).
        hud: draw the time / scene line.
        legend: add a side panel on the right with the time line and the legend (robot, goal, path, plan,
            forecast, contact, the agent classes shown), so nothing covers the scene (off: the frame is
            exactly the scene, as the gymnasium env renders it).
    """

    max_side_px: int = 720
    grid_m: float = 1.0
    obstacle_outline: bool = True
    alpha_levels: int = 4
    hud: bool = True
    legend: bool = False


@dataclass(frozen=True)
class FrameState:
    """What one frame shows. Attributes: time_s; robot_path [t+1, 5] states so far (last = now);
    agent_xy [A, 2] (NaN: absent), agent_radius_m [A], agent_classes [A], reacting [A]; goal [2];
    goal_tolerance_m; robot_radius_m; crowd_mode; plan [N+1, >=2] the controller's planned states (None:
    none); contacts: ((x, y, at_fault), ...) contacts in progress (partner position, whether at fault)."""

    time_s: float
    robot_path: np.ndarray
    agent_xy: np.ndarray
    agent_radius_m: np.ndarray
    agent_classes: np.ndarray
    reacting: np.ndarray
    goal: np.ndarray
    goal_tolerance_m: float
    robot_radius_m: float
    crowd_mode: str
    plan: np.ndarray | None = None
    contacts: tuple[tuple[float, float, bool], ...] = ()


class FrameRenderer:
    """Draws worlds of one scene; build one per scene and call ``draw`` every step."""

    def __init__(self, scene: Scene, config: RenderConfig = RenderConfig(), classes: tuple[str, ...] | None = None) -> None:
        """``classes``: the agent classes the legend lists (None: every known class)."""
        self.scene, self.config = scene, config
        h, w = scene.shape_px
        self.scale = config.max_side_px / max(h, w)  # display px per scene px
        size = (max(1, int(round(w * self.scale))), max(1, int(round(h * self.scale))))
        if scene.image is not None:
            bg = cv2.resize(scene.image, size, interpolation=cv2.INTER_AREA if self.scale < 1 else cv2.INTER_LINEAR)
        else:
            bg = np.full((size[1], size[0], 3), 236, np.uint8)
            if config.grid_m > 0:
                step = config.grid_m / scene.meters_per_pixel * self.scale
                for i in np.arange(0.0, max(size) + step, step):
                    c = int(round(i))
                    cv2.line(bg, (c, 0), (c, size[1]), (222, 222, 222), 1)
                    cv2.line(bg, (0, c), (size[0], c), (222, 222, 222), 1)
        polys = [self.px(np.asarray(p)).astype(np.int32) for p in scene.obstacles]
        if polys and scene.image is None:
            cv2.fillPoly(bg, polys, (120, 120, 120))
        elif polys and config.obstacle_outline:
            cv2.polylines(bg, polys, True, (90, 90, 90), 1, cv2.LINE_AA)
        if config.legend:
            panel = np.full((bg.shape[0], PANEL_PX, 3), 250, np.uint8)
            draw_legend(panel, tuple(CLASS_COLOURS_BGR) if classes is None else classes, top=PANEL_TEXT_PX)
            bg = np.concatenate([bg, panel], axis=1)
        self.background = bg

    def px(self, xy_m: np.ndarray) -> np.ndarray:
        """Display pixel coordinates (float) of world points [..., 2] in metres."""
        return np.asarray(xy_m, float) / self.scene.meters_per_pixel * self.scale

    def _r(self, radius_m: float) -> int:
        return max(3, int(round(radius_m / self.scene.meters_per_pixel * self.scale)))

    def draw(self, world, forecast: Forecast | None = None) -> np.ndarray:
        """RGB uint8 [H, W, 3] of a live world now (path from ``world.recorder``, forecast faded by probability)."""
        snap = world.agents_now()
        return self.draw_state(FrameState(world.time_s, np.asarray(world.recorder.robot, float), snap.positions, snap.radii,
                                          snap.classes, snap.reacting, np.asarray(world.scenario.goal, float),
                                          world.scenario.goal_tolerance_m, world.scenario.robot.radius_m,
                                          world.scenario.crowd_mode), forecast)

    def draw_state(self, st: "FrameState", forecast: Forecast | None = None) -> np.ndarray:
        """RGB uint8 [H, W, 3] of one recorded or live state."""
        img = self.background.copy()
        if forecast is not None and len(forecast.valid):
            self._draw_forecast(img, forecast)
        if st.plan is not None and np.isfinite(st.plan[:, :2]).all() and len(st.plan) > 1:
            cv2.polylines(img, [np.round(self.px(st.plan[:, :2])).astype(np.int32)], False, PLAN_BGR, 2, cv2.LINE_AA)
        path = st.robot_path[:, :2]
        if len(path) > 1:
            cv2.polylines(img, [np.round(self.px(path)).astype(np.int32)], False, PATH_BGR, 2, cv2.LINE_AA)
        g = tuple(np.round(self.px(st.goal)).astype(int))
        cv2.drawMarker(img, g, GOAL_BGR, cv2.MARKER_STAR, max(12, 2 * self._r(st.goal_tolerance_m)), 2, cv2.LINE_AA)
        cv2.circle(img, g, self._r(st.goal_tolerance_m), GOAL_BGR, 1, cv2.LINE_AA)
        for xy, r, cls, reacting in zip(st.agent_xy, st.agent_radius_m, st.agent_classes, st.reacting):
            if not np.isfinite(xy).all():
                continue
            c = tuple(np.round(self.px(xy)).astype(int))
            cv2.circle(img, c, self._r(r), CLASS_COLOURS_BGR.get(str(cls), (128, 128, 128)), -1, cv2.LINE_AA)
            cv2.circle(img, c, self._r(r), REACTING_BGR if reacting else (255, 255, 255), 2 if reacting else 1, cv2.LINE_AA)
        rb = st.robot_path[-1]
        c = tuple(np.round(self.px(rb[:2])).astype(int))
        rr = self._r(st.robot_radius_m)
        cv2.circle(img, c, max(rr, 4), ROBOT_BGR, -1, cv2.LINE_AA)
        cv2.circle(img, c, max(rr, 4), (255, 255, 255), 1, cv2.LINE_AA)
        tip = rb[:2] + st.robot_radius_m * 1.6 * np.array([np.cos(rb[2]), np.sin(rb[2])])
        cv2.line(img, c, tuple(np.round(self.px(tip)).astype(int)), (0, 0, 0), 2, cv2.LINE_AA)
        for x, y, fault in st.contacts:
            colour = CONTACT_BGR if fault else CONTACT_OTHER_BGR
            cv2.circle(img, c, max(rr, 4) + 6, colour, 3, cv2.LINE_AA)
            cv2.line(img, c, tuple(np.round(self.px(np.array([x, y]))).astype(int)), colour, 2, cv2.LINE_AA)
        if self.config.legend:
            self._draw_panel_text(img, st)
        elif st.contacts:
            label = "CONTACT (at fault)" if any(f for _, _, f in st.contacts) else "contact (not at fault)"
            cv2.putText(img, label, (8, 44), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 4, cv2.LINE_AA)
            cv2.putText(img, label, (8, 44), cv2.FONT_HERSHEY_SIMPLEX, 0.6, CONTACT_BGR, 2, cv2.LINE_AA)
        if self.config.hud and not self.config.legend:
            n = int(np.isfinite(st.agent_xy[:, 0]).sum()) if len(st.agent_xy) else 0
            text = f"{self.scene.scene_id}  t={st.time_s:5.1f}s  {st.crowd_mode}  agents={n}"
            if self.scene.image is not None:  # white on a dark outline over photos, dark grey on the plaza
                cv2.putText(img, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(img, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                        (255, 255, 255) if self.scene.image is not None else (60, 60, 60), 1, cv2.LINE_AA)
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)

    def _draw_panel_text(self, img: np.ndarray, st: "FrameState") -> None:
        x0, font = img.shape[1] - PANEL_PX + 8, cv2.FONT_HERSHEY_SIMPLEX
        n = int(np.isfinite(st.agent_xy[:, 0]).sum()) if len(st.agent_xy) else 0
        lines = [(str(self.scene.scene_id), 0.45), (f"t = {st.time_s:5.1f} s", 0.55), (f"{st.crowd_mode}, agents {n}", 0.4)]
        for i, (text, size) in enumerate(lines if self.config.hud else []):
            cv2.putText(img, text, (x0, 18 + 20 * i), font, size, (40, 40, 40), 1, cv2.LINE_AA)
        if st.contacts:
            fault = any(f for _, _, f in st.contacts)
            cv2.putText(img, "CONTACT" if fault else "contact", (x0, 86), font, 0.6, CONTACT_BGR if fault else CONTACT_OTHER_BGR,
                        2, cv2.LINE_AA)
            cv2.putText(img, "at fault" if fault else "not at fault", (x0, 104), font, 0.45, (40, 40, 40), 1, cv2.LINE_AA)

    def _draw_forecast(self, img: np.ndarray, fc: Forecast) -> None:
        prob = np.asarray(fc.probabilities, float)
        rel = prob / np.maximum(prob.max(axis=1, keepdims=True), 1e-12)
        levels = self.config.alpha_levels
        bucket = np.clip(np.ceil(rel * levels).astype(int), 0, levels)  # 0 = invisible
        traj = np.asarray(fc.trajectories, float)
        for lvl in range(1, levels + 1):
            sel = np.argwhere(np.asarray(fc.valid, bool)[:, None] & (bucket == lvl))
            lines = [np.round(self.px(traj[m, k])).astype(np.int32) for m, k in sel if np.isfinite(traj[m, k]).all()]
            if not lines:
                continue
            pts = np.concatenate(lines)  # blend only the lines' bounding box (a whole-frame blend per level is slow)
            x0, y0 = np.clip(pts.min(0) - 3, 0, None)
            x1, y1 = np.minimum(pts.max(0) + 4, (img.shape[1], img.shape[0]))
            if x1 <= x0 or y1 <= y0:
                continue
            roi = img[y0:y1, x0:x1]
            overlay = roi.copy()
            cv2.polylines(overlay, [ln - (x0, y0) for ln in lines], False, FORECAST_BGR, 2, cv2.LINE_AA)
            a = 0.15 + 0.75 * lvl / levels
            cv2.addWeighted(overlay, a, roi, 1 - a, 0, dst=roi)


def draw_legend(img: np.ndarray, classes: tuple[str, ...], top: int = 0) -> None:
    """The legend, drawn into a BGR panel from row ``top`` (once, into the renderer's background)."""
    items = [("robot", ROBOT_BGR, "disc"), ("goal", GOAL_BGR, "star"), ("path", PATH_BGR, "line"),
             ("MPC plan", PLAN_BGR, "line"), ("forecast (alpha = prob.)", FORECAST_BGR, "line"),
             ("contact (at fault)", CONTACT_BGR, "ring")]
    items += [(str(c), CLASS_COLOURS_BGR.get(str(c), (128, 128, 128)), "disc") for c in classes]
    row, font = 15, cv2.FONT_HERSHEY_SIMPLEX
    w = 12 + 22 + max(cv2.getTextSize(t, font, 0.4, 1)[0][0] for t, _, _ in items)
    h = 8 + row * len(items)
    x0, y0 = 0, top
    if y0 + h > img.shape[0] or x0 + w > img.shape[1] + 8:
        return
    for i, (text, colour, kind) in enumerate(items):
        cy, cx = y0 + 4 + row * i + row // 2, x0 + 14
        if kind == "disc":
            cv2.circle(img, (cx, cy), 5, colour, -1, cv2.LINE_AA)
        elif kind == "ring":
            cv2.circle(img, (cx, cy), 5, colour, 2, cv2.LINE_AA)
        elif kind == "star":
            cv2.drawMarker(img, (cx, cy), colour, cv2.MARKER_STAR, 10, 1, cv2.LINE_AA)
        else:
            cv2.line(img, (cx - 8, cy), (cx + 8, cy), colour, 2, cv2.LINE_AA)
        cv2.putText(img, text, (cx + 14, cy + 4), font, 0.4, (30, 30, 30), 1, cv2.LINE_AA)


def render_example(scene_id: str = "little_0", out_png: str | Path = "docs/frame.png", out_mp4: str | Path | None = None,
                   data: str | Path | None = None, seconds: float = 8.0) -> tuple[Path, Path | None]:
    """A PNG frame (and optionally a short MP4) of a robot crossing the scene's busiest line, for the README.

    The loop is the episode core's: ``cv-noise`` (K = 3) forecasts the agents every 0.4 s and the
    ``straight`` controller drives; frames show the forecast the controller saw at each step.
    ``scene_id='synthetic'`` uses the circle-crossing plaza.
    """
    from forecaster.registry import load_forecaster
    from testbed.control import load_controller
    from testbed.placement import busiest_line
    from testbed.runs.episode import Episode
    from testbed.video import write_mp4

    scenario = busiest_line(scene_id, data, duration_s=max(seconds, 1.0))
    episode = Episode(scenario, load_forecaster("cv-noise", k=3), load_controller("straight"), data)
    renderer = FrameRenderer(episode.world.scene, RenderConfig(legend=True))
    frames, mid = [], None
    while not episode.done:
        episode.step()
        frames.append(renderer.draw(episode.world, episode.forecast_seen))
        if episode.world.step_index == episode.world.num_steps // 2:
            mid = frames[-1]
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out_png), cv2.cvtColor(mid if mid is not None else frames[-1], cv2.COLOR_RGB2BGR))
    mp4 = write_mp4(frames, out_mp4, fps=1.0 / scenario.dt_s) if out_mp4 else None
    return out_png, mp4


def record_frames(rec, scene: Scene, arrays: dict[str, np.ndarray], config: RenderConfig = RenderConfig(),
                  steps: "list[int] | None" = None):
    """Frames of a recorded episode (no re-simulation): agents, robot path, goal, the MPC's plan (when the
    record kept plans), contacts in progress, and at each step the forecast the controller could use then
    (the recorded modes). ``steps``: only these state indices (default 1..T, one frame per step)."""
    from testbed.runs.record import held_forecast

    robot = rec.robot_array()
    xy, radii, classes = arrays["agent_xy"], arrays["agent_radius_m"], arrays["agent_classes"]
    renderer = FrameRenderer(scene, config, tuple(sorted({str(c) for c in classes})))
    col = {int(i): j for j, i in enumerate(arrays["agent_ids"])}
    plans = arrays.get("plans")
    mode = rec.meta.get("scenario", {}).get("crowd_mode", "")
    goal, reacting = np.asarray(rec.goal, float), np.zeros(len(radii), bool)
    for t in (range(1, len(robot)) if steps is None else steps):
        held = held_forecast(arrays, t - 1)
        fc = held.forecast if held is not None else None
        now = float(rec.times_s[t])
        touching = tuple((*(xy[t][col[c.agent_id]] if c.agent_id in col else robot[t, :2]), bool(c.at_fault))
                         for c in rec.contacts if c.time_s <= now + 1e-9 and (c.end_s is None or now < c.end_s - 1e-9))
        plan = plans[t - 1] if plans is not None and t - 1 < len(plans) else None
        st = FrameState(now, robot[: t + 1], xy[t], radii, classes, reacting, goal, rec.goal_tolerance_m,
                        rec.robot_radius_m, mode, plan, touching)
        yield renderer.draw_state(st, fc)


def scene_of_record(rec, data=None) -> Scene:
    """The static scene an episode ran in (loaded from the SDD root, or the synthetic plaza)."""
    from testbed.world.scene import SYNTHETIC_SCENE_ID, load_scene, synthetic_scene

    sc = rec.meta.get("scenario", {})
    if sc.get("scene_id", rec.meta.get("scene_id")) == SYNTHETIC_SCENE_ID:
        return synthetic_scene(float(sc.get("synthetic", {}).get("plaza_size_m", 14.0)))
    return load_scene(sc.get("scene_id", rec.meta.get("scene_id")), data)


def render_record_video(rec, out: str | Path, data=None, config: RenderConfig = RenderConfig(), codec: str = "h264",
                        scene: Scene | None = None) -> Path:
    """A browser-playable video (H.264 MP4 or VP9 WebM) of a recorded episode, from its record and arrays
    sidecar (no re-simulation), one frame per step at real-time speed."""
    from testbed.runs.record import load_arrays
    from testbed.video import write_video

    scene = scene if scene is not None else scene_of_record(rec, data)
    return write_video(record_frames(rec, scene, load_arrays(rec), config), out, fps=1.0 / rec.dt_s, codec=codec)
