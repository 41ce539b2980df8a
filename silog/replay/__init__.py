"""Replaying logs in real time: ordered reading, scheduling, Zenoh publishing, recording."""
