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
from testbed.scene import Scene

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
        """RGB uint8 [H, W, 3] of the world now (path from ``world.log``, forecast modes faded by probability)."""
        img = self.background.copy()
        sc = world.scenario
        if forecast is not None and len(forecast.valid):
            self._draw_forecast(img, forecast)
        path = np.asarray(world.log.rows["robot"], float)[:, :2]
        if len(path) > 1:
            cv2.polylines(img, [np.round(self.px(path)).astype(np.int32)], False, PATH_BGR, 2, cv2.LINE_AA)
        g = tuple(np.round(self.px(np.asarray(sc.goal))).astype(int))
        cv2.drawMarker(img, g, GOAL_BGR, cv2.MARKER_STAR, max(12, 2 * self._r(sc.goal_tolerance_m)), 2, cv2.LINE_AA)
        cv2.circle(img, g, self._r(sc.goal_tolerance_m), GOAL_BGR, 1, cv2.LINE_AA)
        snap = world.agents_now()
        for xy, r, cls, reacting in zip(snap.positions, snap.radii, snap.classes, snap.reacting):
            c = tuple(np.round(self.px(xy)).astype(int))
            cv2.circle(img, c, self._r(r), CLASS_COLOURS_BGR.get(str(cls), (128, 128, 128)), -1, cv2.LINE_AA)
            cv2.circle(img, c, self._r(r), REACTING_BGR if reacting else (255, 255, 255), 2 if reacting else 1, cv2.LINE_AA)
        rb = world.robot
        c = tuple(np.round(self.px(rb.position)).astype(int))
        rr = self._r(sc.robot.radius_m)
        cv2.circle(img, c, max(rr, 4), ROBOT_BGR, -1, cv2.LINE_AA)
        cv2.circle(img, c, max(rr, 4), (255, 255, 255), 1, cv2.LINE_AA)
        tip = rb.position + sc.robot.radius_m * 1.6 * np.array([np.cos(rb.theta_rad), np.sin(rb.theta_rad)])
        cv2.line(img, c, tuple(np.round(self.px(tip)).astype(int)), (0, 0, 0), 2, cv2.LINE_AA)
        if self.config.hud:
            text = f"{self.scene.scene_id}  t={world.time_s:5.1f}s  {sc.crowd_mode}  agents={len(snap)}"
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
    """A PNG frame (and optionally a short MP4) of a robot crossing the scene's crowd, for the README.

    The robot runs a plain go-to-goal pursuit and the drawn forecast is an illustrative
    constant-velocity fan (3 modes: straight 0.6, ±15° 0.2 each), not a forecaster's output.
    ``scene_id='synthetic'`` uses the circle-crossing plaza.
    """
    from testbed.crowd import make_world
    from testbed.env import default_scenario
    from testbed.video import write_mp4

    scenario = default_scenario(scene_id, data, duration_s=max(seconds, 1.0))
    world = make_world(scenario, data)
    renderer = FrameRenderer(world.scene)
    frames, mid = [], None
    while not world.done and not world.reached_goal:
        fc = constant_velocity_fan(world)
        err = np.arctan2(*(np.asarray(scenario.goal) - world.robot.position)[::-1]) - world.robot.theta_rad
        err = float(np.arctan2(np.sin(err), np.cos(err)))
        world.step(0.9 if abs(err) < 0.6 else 0.2, 2.0 * err)
        frames.append(renderer.draw(world, fc))
        if world.step_index == world.num_steps // 2:
            mid = frames[-1]
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out_png), cv2.cvtColor(mid if mid is not None else frames[-1], cv2.COLOR_RGB2BGR))
    mp4 = write_mp4(frames, out_mp4, fps=1.0 / scenario.dt_s) if out_mp4 else None
    return out_png, mp4


def constant_velocity_fan(world, k_angles_deg: tuple[float, ...] = (0.0, 15.0, -15.0),
                          probs: tuple[float, ...] = (0.6, 0.2, 0.2)) -> Forecast:
    """An illustrative forecast of the observed agents: constant velocity, rotated by a few angles."""
    obs = world.control_observation()
    valid = np.isfinite(obs.agent_positions[:, 0])
    t = np.arange(13) * 0.4
    out = np.zeros((len(valid), len(k_angles_deg), 13, 2))
    for k, a in enumerate(np.deg2rad(k_angles_deg)):
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        v = np.nan_to_num(obs.agent_velocities) @ rot.T
        out[:, k] = np.nan_to_num(obs.agent_positions)[:, None, :] + t[None, :, None] * v[:, None, :]
    p = np.tile(np.asarray(probs, float), (len(valid), 1))
    return Forecast(out, p, obs.agent_radius_m, valid)
