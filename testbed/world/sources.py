"""Agent sources: where an episode's crowd comes from, one adapter per source behind one interface.

``annotations`` (SDD raw 30 fps boxes, every class), ``trajnet`` (the TrajNet windows of a video,
pedestrians) and ``synthetic`` (the embedded social-force crowd, no data) each turn a Scenario
into a (Scene, Crowd). ``make_world`` validates the scenario and builds the World through the
scenario's source; a new source is one class added to ``SOURCES``.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Protocol

import numpy as np

from forecaster.constants import RAW_FPS
from forecaster.data.annotations import RawAnnotations, annotated_scenes, load_annotations
from forecaster.data.root import resolve_data_root
from testbed.scenario.spec import Scenario
from testbed.world.crowd import Crowd, CrowdParams, LoggedCrowd, history_steps_for, tracks_from_annotations
from testbed.world.physics import World
from testbed.world.recorder import RecorderConfig
from testbed.world.scene import SYNTHETIC_SCENE_ID, Scene, load_scene, synthetic_scene
from testbed.world.social_force import SocialForceCrowd


class AgentSource(Protocol):
    """Builds the static scene and the crowd of a scenario (raising ValueError naming the field at fault)."""

    def build(self, scenario: Scenario, data: str | Path | None, params: CrowdParams) -> tuple[Scene, Crowd]: ...


@lru_cache(maxsize=32)
def cached_annotations(scene_id: str, root: Path) -> RawAnnotations:
    """The raw annotations of a video, parsed once per process."""
    return load_annotations(scene_id, root)


@lru_cache(maxsize=4)
def trajnet_annotations(scene_id: str, root: Path) -> RawAnnotations:
    """TrajNet windows of one scene (both splits) as annotation-like tracks (metaId = track id, all pedestrians)."""
    from forecaster.data.trajnet import load_split

    parts = [s.select(s.scene_id == scene_id) for s in (load_split("test", root), load_split("train-full", root))]
    parts = [s for s in parts if len(s)]
    if not parts:
        raise ValueError(f"no TrajNet trajectories of scene {scene_id!r} in {root}/trajnet")
    tid = np.concatenate([np.repeat(s.meta_id, s.frames.shape[1]) for s in parts])
    frame = np.concatenate([s.frames.ravel() for s in parts])
    xy = np.concatenate([s.xy_px.reshape(-1, 2) for s in parts])
    order = np.lexsort((frame, tid))
    n = len(tid)
    return RawAnnotations(tid[order], frame[order], xy[order], np.zeros(n, bool), np.zeros(n, bool),
                          np.array(["Pedestrian"] * n), f"{root}/trajnet ({scene_id})")


def check_window(scenario: Scenario, ann: RawAnnotations) -> None:
    """The episode's time window must lie inside the annotated span of the video."""
    first_s, last_s = float(ann.frame.min()) / RAW_FPS, float(ann.frame.max()) / RAW_FPS
    end_s = scenario.start_s + scenario.duration_s
    if scenario.start_s < first_s - 1e-9:
        raise ValueError(f"Scenario {scenario.name!r}: start_s = {scenario.start_s} s is before the first annotated frame of "
                         f"{scenario.scene_id} ({first_s:.2f} s); expected {first_s:.2f} <= start_s")
    if end_s > last_s + 1e-9:
        raise ValueError(f"Scenario {scenario.name!r}: start_s + duration_s = {scenario.start_s} + {scenario.duration_s} = "
                         f"{end_s:.2f} s is beyond the last annotated frame of {scenario.scene_id} ({last_s:.2f} s); "
                         f"expected start_s + duration_s <= {last_s:.2f}")


class _LoggedSource:
    """Shared by the two logged sources: annotations -> tracks on the step grid -> replay/reactive crowd."""

    def annotations(self, scenario: Scenario, root: Path) -> RawAnnotations:
        raise NotImplementedError

    def build(self, scenario: Scenario, data: str | Path | None, params: CrowdParams) -> tuple[Scene, Crowd]:
        root = resolve_data_root(data)
        if scenario.scene_id == SYNTHETIC_SCENE_ID:
            raise ValueError(f"Scenario {scenario.name!r}: scene_id 'synthetic' has no logged agents; expected "
                             f"agent_source='synthetic', got {scenario.agent_source!r}")
        ann = self.annotations(scenario, root)
        check_window(scenario, ann)
        scene = load_scene(scenario.scene_id, root)
        tracks = tracks_from_annotations(ann, scene.meters_per_pixel, scenario.start_s, scenario.duration_s,
                                         scenario.dt_s, params)
        return scene, LoggedCrowd(tracks, scenario.crowd_mode, params, scene)


class AnnotationsSource(_LoggedSource):
    """SDD raw annotations of the video (every class)."""

    def annotations(self, scenario: Scenario, root: Path) -> RawAnnotations:
        known = annotated_scenes(root)
        if scenario.scene_id not in known:
            raise ValueError(f"Scenario {scenario.name!r}: scene_id {scenario.scene_id!r} has no raw annotations under "
                             f"{root}/annotations; expected one of: {', '.join(known + [SYNTHETIC_SCENE_ID])}")
        return cached_annotations(scenario.scene_id, root)


class TrajnetSource(_LoggedSource):
    """The TrajNet windows of the video (pedestrians only)."""

    def annotations(self, scenario: Scenario, root: Path) -> RawAnnotations:
        return trajnet_annotations(scenario.scene_id, root)


class SyntheticSource:
    """The embedded social-force crowd on an empty plaza (no data needed)."""

    def build(self, scenario: Scenario, data: str | Path | None, params: CrowdParams) -> tuple[Scene, Crowd]:
        if scenario.scene_id != SYNTHETIC_SCENE_ID:
            raise ValueError(f"Scenario {scenario.name!r}: agent_source 'synthetic' needs scene_id {SYNTHETIC_SCENE_ID!r}, "
                             f"got {scenario.scene_id!r}")
        cfg = scenario.synthetic
        crowd = SocialForceCrowd(cfg, scenario.crowd_mode, scenario.dt_s, scenario.seed, np.array(scenario.robot_start[:2]),
                                 np.array(scenario.goal), scenario.robot.radius_m, params.radius_of(["Pedestrian"])[0],
                                 params.social, history_steps_for(scenario.dt_s, params),
                                 engage_accel_mps2=params.engage_accel_mps2)
        return synthetic_scene(cfg.plaza_size_m), crowd


SOURCES: dict[str, AgentSource] = {"annotations": AnnotationsSource(), "trajnet": TrajnetSource(),
                                   "synthetic": SyntheticSource()}


def make_world(scenario: Scenario, data: str | Path | None = None, params: CrowdParams = CrowdParams(),
               recorder: RecorderConfig = RecorderConfig()) -> World:
    """Validate the scenario against its data and build the World (scene and annotations are cached).

    Raises ValueError (naming the scenario, field, value and what was expected) for an unknown
    scene, a time window outside the annotated part of the video (some videos, e.g. nexus_5, are
    annotated only from 16.7 s), a robot start inside an obstacle or an agent, or a goal off the
    walkable area; DataRootError when the SDD root is missing.
    """
    scene, crowd = SOURCES[scenario.agent_source].build(scenario, data, params)
    return World(scenario, scene, crowd, recorder)
