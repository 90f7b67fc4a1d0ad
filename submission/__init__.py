"""Builds the single-file Robotarium upload (see `submission.build`)."""
