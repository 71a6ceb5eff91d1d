"""The map pipeline: observations from frames, maps built from them, maps scored. Pure: no files, no config."""

from semmap.pipeline.build import BuildStats, build_maps
from semmap.pipeline.frames import SceneFrames, drop_teleports, evenly, select_frames
from semmap.pipeline.observe import GridSettings, Observer, TrackKeypoints, check_prediction
from semmap.pipeline.report import combined_block, method_block
from semmap.pipeline.score import MapScore, MatchSettings, View, gt_cloud, score_maps

__all__ = ["BuildStats", "GridSettings", "MapScore", "MatchSettings", "Observer", "SceneFrames", "TrackKeypoints",
           "View", "build_maps", "check_prediction", "combined_block", "drop_teleports", "evenly", "gt_cloud",
           "method_block", "score_maps", "select_frames"]
