"""The results service (FastAPI): browse runs, sweeps, metrics, renders and meshes over HTTP.

``python -m service --runs runs/`` serves a runs directory; :func:`service.app.create_app` builds
the app. It reads records through :mod:`sdfrecon.records.runs` and never imports torch.
"""
