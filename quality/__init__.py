"""Judging scans and maps, by algorithm family: :mod:`quality.alignability` (how well a scan
pins the pose down, and cost maps from it), :mod:`quality.coral` (are two scans aligned?),
:mod:`quality.maps` (map building, defects and map-quality detectors) and
:mod:`quality.granger` (does one series precede another?). Algorithms over points, poses and
grids only: nothing here loads data, simulates or writes results."""
