"""Energetic swarm control as a robot simulator."""
