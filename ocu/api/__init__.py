"""The operator's REST API (FastAPI): thin routes over the service."""

from ocu.api.app import create_app

__all__ = ["create_app"]
