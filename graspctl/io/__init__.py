"""Readers and writers: captures, point clouds, labels and grasp files. Nothing here knows about planning."""
