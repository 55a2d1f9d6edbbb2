"""The web GUI of section 5.3 and its REST API: `emrec serve` (FastAPI + uvicorn).

The four views of the thesis's GUI (overview, detailed view, training, evaluation; appendix B)
are one page served from ``emrec/web/static/``, on an HTTP API that other programs can call too.
Like every interface, a thin shell around `emrec.Recognizer`:

- `emrec.web.app`      the FastAPI application: `create_app(...)`, the routes, HTTP errors;
- `emrec.web.service`  what the routes share: the served model, background jobs, step images;
- `emrec.web.roots`    path inputs confined to the configured data roots;
- `emrec.web.uploads`  uploads checked (size, pixel count) and decoded by emrec's one image loader;
- `emrec.web.cli`      the `serve` subcommand (FastAPI and uvicorn are imported only when it runs).

This package imports nothing heavy itself, so `emrec recognize` never loads FastAPI.
"""
