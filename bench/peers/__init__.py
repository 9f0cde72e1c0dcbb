"""Peer baselines: other projects' policies trained and scored on our tasks and seeds."""
