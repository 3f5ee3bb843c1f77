"""From a capture to a map: the sensor (reconstruction), fusion, scoring and alignment.

* :mod:`sonar_env.perception.sensor`: a capture reconstructed into detections (OMP-C).
* :mod:`sonar_env.perception.mapping`: log-odds fusion of readings into a world map.
* :mod:`sonar_env.perception.matching`: blobs of the map matched to the true poles.
* :mod:`sonar_env.perception.alignment`: a reading's pose corrected against the map.
"""

from sonar_env.geometry import WorldGrid
from sonar_env.perception.alignment import PointAlignmentConfig, align_points
from sonar_env.perception.mapping import FusionConfig, MapScore, OccupancyMap, score_map
from sonar_env.perception.matching import MatchScore, blobs, match
from sonar_env.perception.sensor import Reading, SonarSensor

__all__ = [
    "FusionConfig",
    "MapScore",
    "MatchScore",
    "OccupancyMap",
    "PointAlignmentConfig",
    "Reading",
    "SonarSensor",
    "WorldGrid",
    "align_points",
    "blobs",
    "match",
    "score_map",
]
