"""Fingertip detection and gripper open/close labels.

``coco`` reads and writes labels as COCO keypoints; ``model`` is a small heatmap network trained
from scratch; ``train`` and ``predict`` are what the CLI and the worker call; ``gripper`` turns
fingertip distance into a state with a calibrated threshold and hysteresis.
"""
