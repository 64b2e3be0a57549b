"""Cameras and videos as images in real time, for both processes."""
