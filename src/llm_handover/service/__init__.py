"""The HTTP service (``llm-handover serve``): the pipeline behind a typed, bounded FastAPI app.

Layering: above the pipeline (it runs :mod:`llm_handover.pipeline` in worker processes); nothing below
imports it. ``create_app(settings)`` builds the app; see docs/service.md.
"""

from llm_handover.service.settings import ServiceSettings, load_settings


def create_app(settings: ServiceSettings | None = None):
    """The ASGI app (imports FastAPI on first use)."""
    from llm_handover.service.app import create_app as _create

    return _create(settings)


__all__ = ["ServiceSettings", "create_app", "load_settings"]
