"""Frames of an episode: the scene image (or a plain plaza), agents by class, robot, goal, path, forecasts.

``FrameRenderer(scene).draw(world, forecast)`` returns an RGB uint8 frame; the background is
resized once per renderer, so drawing costs a copy and a few primitives per step.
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


@dataclass(frozen=True)
class RenderConfig:
    """Attributes:
        max_side_px: the frame's longer side (the scene is scaled to it, up or down).
        grid_m: grid spacing drawn on a plain plaza (0: none).
        obstacle_outline: draw the obstacle polygons (thin grey) over SDD images.
        alpha_levels: forecast modes are blended in this many opacity levels (by probability).
        hud: draw the time / scene line.
    """

    max_side_px: int = 720
    grid_m: float = 1.0
    obstacle_outline: bool = True
    alpha_levels: int = 4
    hud: bool = True


@dataclass(frozen=True)
class FrameState:
    """What one frame shows. Attributes: time_s; robot_path [t+1, 5] states so far (last = now);
    agent_xy [A, 2] (NaN: absent), agent_radius_m [A], agent_classes [A], reacting [A]; goal [2];
    goal_tolerance_m; robot_radius_m; crowd_mode."""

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


class FrameRenderer:
    """Draws worlds of one scene; build one per scene and call ``draw`` every step."""

    def __init__(self, scene: Scene, config: RenderConfig = RenderConfig()) -> None:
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
        self.background = bg

    def px(self, xy_m: np.ndarray) -> np.ndarray:
        """Display pixel coordinates (float) of world points [..., 2] in metres."""
        return np.asarray(xy_m, float) / self.scene.meters_per_pixel * self.scale

    def _r(self, radius_m: float) -> int:
        return max(2, int(round(radius_m / self.scene.meters_per_pixel * self.scale)))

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
        if self.config.hud:
            n = int(np.isfinite(st.agent_xy[:, 0]).sum()) if len(st.agent_xy) else 0
            text = f"{self.scene.scene_id}  t={st.time_s:5.1f}s  {st.crowd_mode}  agents={n}"
            if self.scene.image is not None:  # white on a dark outline over photos, dark grey on the plaza
                cv2.putText(img, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(img, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                        (255, 255, 255) if self.scene.image is not None else (60, 60, 60), 1, cv2.LINE_AA)
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)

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
            overlay = img.copy()
            cv2.polylines(overlay, lines, False, FORECAST_BGR, 2, cv2.LINE_AA)
            a = 0.15 + 0.75 * lvl / levels
            cv2.addWeighted(overlay, a, img, 1 - a, 0, dst=img)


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
    renderer = FrameRenderer(episode.world.scene)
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


def record_frames(rec, scene: Scene, arrays: dict[str, np.ndarray], config: RenderConfig = RenderConfig()):
    """Frames of a recorded episode (no re-simulation): agents, robot path, goal, and at each step the
    forecast the controller could use then (the recorded modes)."""
    renderer = FrameRenderer(scene, config)
    robot = rec.robot_array()
    xy, radii, classes = arrays["agent_xy"], arrays["agent_radius_m"], arrays["agent_classes"]
    starts = np.concatenate([[0], np.cumsum(arrays["fc_rows"])])
    mode = rec.meta.get("scenario", {}).get("crowd_mode", "")
    for t in range(1, len(robot)):
        fc = None
        usable = np.flatnonzero(arrays["fc_available_step"] <= t - 1)
        if usable.size and arrays["fc_traj"].shape[1] > 0:
            f = usable[-1]
            a, b = starts[f], starts[f + 1]
            step0 = xy[int(arrays["fc_step"][f])]
            col = {int(i): j for j, i in enumerate(arrays["agent_ids"])}
            cur = np.array([step0[col[int(i)]] if int(i) in col else [np.nan, np.nan] for i in arrays["fc_ids"][a:b]], float)
            traj = np.concatenate([np.repeat(cur[:, None, None], arrays["fc_traj"].shape[1], 1), arrays["fc_traj"][a:b]], 2)
            fc = Forecast(traj, arrays["fc_prob"][a:b], np.zeros(b - a), np.ones(b - a, bool))
        st = FrameState(float(rec.times_s[t]), robot[: t + 1], xy[t], radii, classes, np.zeros(len(radii), bool),
                        np.asarray(rec.goal, float), rec.goal_tolerance_m, rec.robot_radius_m, mode)
        yield renderer.draw_state(st, fc)


def scene_of_record(rec, data=None) -> Scene:
    """The static scene an episode ran in (loaded from the SDD root, or the synthetic plaza)."""
    from testbed.world.scene import SYNTHETIC_SCENE_ID, load_scene, synthetic_scene

    sc = rec.meta.get("scenario", {})
    if sc.get("scene_id", rec.meta.get("scene_id")) == SYNTHETIC_SCENE_ID:
        return synthetic_scene(float(sc.get("synthetic", {}).get("plaza_size_m", 14.0)))
    return load_scene(sc.get("scene_id", rec.meta.get("scene_id")), data)


def render_record_video(rec, out_mp4: str | Path, data=None) -> Path:
    """An MP4 of a recorded episode, from its record and arrays sidecar."""
    from testbed.runs.record import load_arrays
    from testbed.video import write_mp4

    return write_mp4(record_frames(rec, scene_of_record(rec, data), load_arrays(rec)), out_mp4, fps=1.0 / rec.dt_s)
