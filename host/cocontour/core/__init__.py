"""The model: the cell's types, kinematics, contours, speed profiles, the servo
model, collision and metrics. Imports nothing else of cocontour."""
