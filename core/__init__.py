"""The conventions every layer shares, NumPy only: poses and rotations (``geometry``), camera
trajectories and TUM files (``trajectory``), the action vector and its mirror (``action``), frame
sizes and pixel maps (``frames``), fingertip labels as COCO keypoints (``coco``), and the quality
flags' registry (``flags``). Nothing here imports another part of DemoAT.
"""
