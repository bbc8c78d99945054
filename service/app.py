"""The results service: a FastAPI app over a runs directory (JSON API, pages, files, offline docs).

``create_app(Settings(runs_dir=...))`` builds the app; ``python -m service`` runs it with uvicorn.
It reads run records through :mod:`sdfrecon.records.runs` and never imports torch.
"""
from __future__ import annotations

import os
from contextlib import asynccontextmanager
from pathlib import Path
from typing import AsyncIterator

from fastapi import FastAPI, Request
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from service import api, pages
from service.deps import Settings, State
from service.glb import GlbCache
from service.index import RunIndex

STATIC_DIR = Path(__file__).resolve().parent / "static"

# front-end libraries installed by npm (web/package.json) and the URL prefix each is served at
VENDOR_MOUNTS = {
    "/vendor/three/build": ("three", "build"),
    "/vendor/three/addons": ("three", "examples/jsm"),
    "/vendor/swagger-ui": ("swagger-ui-dist", ""),
}


def vendor_available(settings: Settings) -> dict[str, bool]:
    """Return which front-end libraries are installed: ``{"three": bool, "swagger-ui-dist": bool}``."""
    return {pkg: (settings.web_modules / pkg / "package.json").is_file()
            for pkg in ("three", "swagger-ui-dist")}


def _docs_page(settings: Settings) -> HTMLResponse:
    if not vendor_available(settings)["swagger-ui-dist"]:
        return HTMLResponse(
            "<!doctype html><title>API docs</title><link rel=icon href='data:,'>"
            "<p>The interactive API docs need swagger-ui-dist: run <code>bash scripts/setup_service.sh"
            "</code>. The schema is at <a href='/openapi.json'>/openapi.json</a>.</p>", status_code=503)
    return get_swagger_ui_html(
        openapi_url="/openapi.json", title="sdfrecon results service — API",
        swagger_js_url="/vendor/swagger-ui/swagger-ui-bundle.js",
        swagger_css_url="/vendor/swagger-ui/swagger-ui.css",
        swagger_favicon_url="/static/favicon.svg",
        swagger_ui_parameters={"validatorUrl": None, "defaultModelsExpandDepth": 0})


def create_app(settings: Settings) -> FastAPI:
    """Return the app serving ``settings.runs_dir``: ``/api/...``, pages, ``/docs`` (offline)."""
    index = RunIndex(settings.runs_dir, stale_after_s=settings.stale_after_s,
                     refresh_interval_s=settings.refresh_interval_s, index_path=settings.index_path,
                     cache_dir=Path(settings.cache_dir).parent / "index")

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        if settings.refresh_interval_s > 0:
            index.start()  # sync in the background from the start, not at the first request
        try:
            yield
        finally:
            index.close()

    app = FastAPI(
        title="sdfrecon results service",
        version="1.0",
        description="Browse runs, sweeps, metrics, renders and meshes of an sdfrecon runs directory.",
        docs_url=None, redoc_url=None, lifespan=lifespan,
    )
    app.state.sdf = State(settings=settings, index=index, glb=GlbCache(settings.cache_dir))
    app.include_router(api.router)
    app.include_router(pages.router)

    @app.get("/docs", include_in_schema=False)
    def docs() -> HTMLResponse:
        """Return Swagger UI, loading its assets from this server (works offline)."""
        return _docs_page(settings)

    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    for prefix, (pkg, sub) in VENDOR_MOUNTS.items():
        d = settings.web_modules / pkg / sub
        if d.is_dir():
            app.mount(prefix, StaticFiles(directory=d), name=prefix.strip("/").replace("/", "-"))

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException):
        """JSON errors under /api; an HTML page elsewhere."""
        if request.url.path.startswith("/api") or request.url.path == "/openapi.json" or \
                "text/html" not in request.headers.get("accept", ""):
            return JSONResponse({"detail": exc.detail}, status_code=exc.status_code,
                                headers=getattr(exc, "headers", None))
        return pages.error_page(request, exc.status_code, str(exc.detail))

    return app


def create_app_from_env() -> FastAPI:
    """Return the app configured by ``SDFRECON_RUNS`` (default ``runs``), for ``uvicorn --factory``."""
    return create_app(Settings(runs_dir=Path(os.environ.get("SDFRECON_RUNS", "runs")),
                               stale_after_s=float(os.environ.get("SDFRECON_STALE_AFTER_S", 600)),
                               refresh_interval_s=float(os.environ.get("SDFRECON_REFRESH_S", 1.0)),
                               index_path=Path(os.environ["SDFRECON_INDEX"]) if os.environ.get("SDFRECON_INDEX")
                               else None))
