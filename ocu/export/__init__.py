"""Exports of a plan: GeoJSON, QGroundControl missions, a PNG plot."""
