"""Vicon CSV ingest, sagittal projection, derivatives, replay and parameter estimation for the kneed walker."""
