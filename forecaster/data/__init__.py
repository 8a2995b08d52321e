"""SDD readers: TrajNet split, raw annotations, scene assets, scales."""

from forecaster.data.annotations import RawAnnotations, ResampledTracks, load_annotations, read_annotations, resample
from forecaster.data.root import ENV_VAR, DataRootError, data_available, resolve_data_root
from forecaster.data.scenes import SceneAssets, load_onroad_mask, load_scene_assets
from forecaster.data.trajnet import VAL_VIDEOS, TrajnetSamples, load_samples, load_split, read_trajnet_csv

__all__ = [
    "ENV_VAR", "DataRootError", "RawAnnotations", "ResampledTracks", "SceneAssets", "TrajnetSamples", "VAL_VIDEOS",
    "data_available", "load_annotations", "load_onroad_mask", "load_samples", "load_scene_assets", "load_split",
    "read_annotations", "read_trajnet_csv", "resample", "resolve_data_root",
]
