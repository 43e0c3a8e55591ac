"""The labelling server: one FastAPI app over a run's :class:`~reedrl.human.store.LabelStore`.

Routes (JSON unless said otherwise):

- ``GET /``: the labelling page (``?token=`` once when a token is set: it is swapped for an
  HttpOnly, SameSite=Strict cookie and the page reloads without it);
- ``GET /api/health``: liveness, no data;
- ``GET /api/state[?labeller=NAME]``: instruction, frame rates, progress of the session being
  labelled, that labeller's answers and mean time per label, agreement;
- ``GET /api/stats`` (JSON) and ``GET /stats`` (a page of it): per labeller, answers, time per
  label, gold accuracy and agreement with others (``reedrl label RUN --stats`` prints the same);
- ``POST /api/next`` ``{labeller}``: lease a query (or ``{"query": null}``: nothing to label);
- ``GET /api/clip/{query_id}/{left|right}``: a clip (MP4, Range requests answered with 206);
- ``POST /api/answer`` ``{query_id, labeller, choice, client_id, ms, replays}``;
- ``POST /api/undo`` ``{labeller}``: take back the labeller's last answer while its query is open.

Security (none of it optional): the server binds 127.0.0.1 unless told otherwise and refuses a
non-loopback address without a token; the token is compared in constant time; the Host header
must name an allowed host (DNS rebinding); a request whose ``Origin`` is not the page's own
(scheme, host and port) or
``Sec-Fetch-Site: cross-site`` is refused and no CORS header is ever sent; a POST must be JSON
and carry ``X-Reedrl: 1`` (a cross-site form cannot set it); bodies are capped at
:data:`MAX_BODY` bytes and validated (choices from a fixed set, bounded numbers, names by
pattern); clips are looked up by integer query id, so no request names a file; nothing from a
request is evaluated. Tokens are never logged.
"""

import hmac
import os
import socket
import sys
import threading
import time
import urllib.parse
import urllib.request
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from reedrl.errors import ConfigError, ReedrlError
from reedrl.human.config import is_loopback
from reedrl.human.store import LABELLER, LabelStore, StoreError

MAX_BODY = 2048
"""Largest request body accepted, bytes (an answer is about 150)."""
COOKIE = "reedrl_token"
TOKEN_ENV = "REEDRL_HUMAN_TOKEN"
"""The token reaches a server process through this variable, never its command line."""
PUBLIC_URL_ENV = "REEDRL_HUMAN_PUBLIC_URL"
"""``human.public_url`` of the trainer that starts a server process."""


class ServerError(ReedrlError):
    """A server that cannot start (extra missing, port taken, no token on an exposed host)."""


def require_extra() -> None:
    """One-line error when the ``reedrl[human]`` extra is not installed."""
    missing = []
    for module in ("fastapi", "uvicorn", "imageio_ffmpeg"):
        try:
            __import__(module)
        except ImportError:
            missing.append(module)
    if missing:
        raise ServerError(f"the human teacher needs the reedrl[human] extra ({', '.join(missing)} missing): pip install 'reedrl[human]'")


def check_port(host: str, port: int) -> None:
    """One-line error when ``host:port`` cannot be bound (taken, or not an address here)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError as exc:
            raise ServerError(f"human.port={port}: cannot listen on {host}:{port} ({exc.strerror or exc}); choose another --port") from None


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind((host, 0))
        return int(probe.getsockname()[1])


@dataclass
class ServerSettings:
    """What the app needs besides the store and the clips."""

    token: str | None = None
    allowed_hosts: tuple[str, ...] = ("127.0.0.1", "localhost", "[::1]")
    invites: dict[str, str] = field(default_factory=dict)
    """Labeller name -> that labeller's own token (``reedrl label --invite NAME``): its holder is
    let in, and leases, answers and undoes only as that name."""
    public_origins: tuple[str, ...] = ()
    """Origins (``scheme://host[:port]``) the page may also be loaded from: a ``--public-url``
    behind a proxy that terminates TLS, whose requests reach this server as plain http."""
    instruction: str = ""
    fps: float = 25.0
    real_fps: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def create_app(store: LabelStore, clips: Any, settings: ServerSettings) -> Any:
    """The FastAPI app. ``clips`` has ``get(query_id, segment) -> Path`` and ``prefetch(query_id)``
    (:class:`reedrl.human.clips.ClipCache`)."""
    from fastapi import FastAPI, HTTPException, Request
    from fastapi.responses import (
        FileResponse,
        HTMLResponse,
        JSONResponse,
        RedirectResponse,
        Response,
    )
    from pydantic import BaseModel, ConfigDict, Field

    labeller_field = Field(pattern=LABELLER.pattern)

    class NextBody(BaseModel):
        model_config = ConfigDict(extra="forbid")
        labeller: str = labeller_field

    class AnswerBody(BaseModel):
        model_config = ConfigDict(extra="forbid")
        query_id: int = Field(ge=1, le=2**62)
        labeller: str = labeller_field
        choice: Literal["left", "right", "equal", "skip"]
        client_id: str = Field(pattern=r"^[A-Za-z0-9\-]{8,64}$")
        ms: int | None = Field(default=None, ge=0, le=86_400_000)
        replays: int = Field(default=0, ge=0, le=10_000)
        wait_ms: int | None = Field(default=None, ge=0, le=86_400_000)

    app = FastAPI(docs_url=None, redoc_url=None, openapi_url=None)
    page = resources.files("reedrl.human").joinpath("static/label.html").read_text()
    stats_html = resources.files("reedrl.human").joinpath("static/stats.html").read_text()
    allowed = {host.lower() for host in settings.allowed_hosts}
    public_origins = tuple(origin for origin in map(_origin, settings.public_origins) if origin)  # never "" (opaque)
    token = settings.token

    def host_of(value: str) -> str:
        value = value.strip().lower()
        if value.startswith("["):
            return value[: value.find("]") + 1]
        return value.rsplit(":", 1)[0] if value.count(":") == 1 else value

    def own_origin(request: Request) -> str:
        """``scheme://host:port`` of the page this server served, from the request's Host."""
        scheme = request.url.scheme
        return _origin(f"{scheme}://{request.headers.get('host', '')}")

    invited = dict(settings.invites)

    def invitee(given: str) -> str | None:
        """The labeller whose invitation token ``given`` is (constant time), or None."""
        found = None
        for name, secret in invited.items():
            if hmac.compare_digest(given.encode(), secret.encode()):
                found = name
        return found

    def credential(request: Request) -> str:
        return request.cookies.get(COOKIE) or request.headers.get("x-reedrl-token") or ""

    def authorised(request: Request) -> bool:
        if token is None and not invited:
            return True
        given = credential(request)
        return (token is not None and hmac.compare_digest(given.encode(), token.encode())) or invitee(given) is not None

    def acting_as(request: Request, labeller: str) -> None:
        """An invited labeller acts only as themselves (the run's own token acts as anyone)."""
        name = invitee(credential(request))
        if name is not None and labeller != name:
            raise HTTPException(status_code=403, detail=f"this invitation is {name}'s: it cannot act as {labeller!r}")

    @app.middleware("http")
    async def guard(request: Request, call_next: Any) -> Any:
        if host_of(request.headers.get("host", "")) not in allowed:
            return JSONResponse({"detail": "host not allowed"}, status_code=403)
        origin = request.headers.get("origin")
        # Scheme, host and port (a page on another port of the same host is another site).
        if origin is not None and _origin(origin) not in (own_origin(request), *public_origins):
            return JSONResponse({"detail": "cross-origin requests are refused"}, status_code=403)
        if request.headers.get("sec-fetch-site") == "cross-site":
            return JSONResponse({"detail": "cross-site requests are refused"}, status_code=403)
        path = request.url.path
        if path not in ("/", "/api/health", "/favicon.ico") and not authorised(request):
            return JSONResponse({"detail": "missing or wrong token"}, status_code=401)
        if request.method == "POST":
            length = request.headers.get("content-length")
            if length is None or not length.isdigit():
                return JSONResponse({"detail": "a POST needs a Content-Length"}, status_code=411)
            if int(length) > MAX_BODY:
                return JSONResponse({"detail": f"body larger than {MAX_BODY} bytes"}, status_code=413)
            if request.headers.get("content-type", "").split(";")[0].strip() != "application/json":
                return JSONResponse({"detail": "a POST body must be application/json"}, status_code=415)
            if request.headers.get("x-reedrl") != "1":
                return JSONResponse({"detail": "a POST needs the X-Reedrl: 1 header"}, status_code=403)
        response = await call_next(request)
        response.headers["X-Content-Type-Options"] = "nosniff"
        response.headers["Referrer-Policy"] = "no-referrer"
        response.headers["X-Frame-Options"] = "DENY"
        return response

    @app.exception_handler(StoreError)
    async def store_error(request: Request, exc: StoreError) -> Any:
        return JSONResponse({"detail": str(exc)}, status_code=exc.status)

    @app.get("/favicon.ico")
    def favicon() -> Response:
        # Browsers ask for it on every page; a 404 there is noise in the server's log.
        return Response(FAVICON, media_type="image/svg+xml", headers={"Cache-Control": "max-age=86400"})

    @app.get("/")
    def index(request: Request) -> Any:
        given = request.query_params.get("token")
        if (token is not None or invited) and given is not None:
            name = invitee(given)
            if name is None and not (token is not None and hmac.compare_digest(given.encode(), token.encode())):
                return Response("wrong token", status_code=401, media_type="text/plain")
            # An invitation fixes the page's labeller name; else a valid ?labeller= is kept.
            asked = request.query_params.get("labeller", "")
            name = name or (asked if LABELLER.match(asked) else None)
            response = RedirectResponse("/" if name is None else f"/?labeller={name}", status_code=303)
            response.set_cookie(COOKIE, given, httponly=True, samesite="strict")
            return response
        if not authorised(request):
            return Response("this labelling server needs its token: open the URL it printed (…/?token=…)",
                            status_code=401, media_type="text/plain")
        return HTMLResponse(page, headers={"Cache-Control": "no-store", "Content-Security-Policy":
                                           "default-src 'self'; style-src 'self' 'unsafe-inline'; script-src 'unsafe-inline'; media-src 'self'"})

    @app.get("/api/health")
    def health() -> dict[str, Any]:
        return {"ok": True, "clips_ready": bool(getattr(clips, "ready", True))}

    def mine(labeller: str | None) -> dict[str, Any] | None:
        """The labeller's own figures (answers, mean time per label), from the store: the page
        shows these, so they survive a reload and agree with ``--stats``."""
        if labeller is None or not LABELLER.match(labeller):
            return None
        for row in store.labeller_stats()["labellers"]:
            if row["labeller"] == labeller:
                return {"answers": row["answers"], "ms_mean": row["ms_mean"]}
        return {"answers": 0, "ms_mean": None}

    @app.get("/api/state")
    def state(request: Request, labeller: str | None = None) -> dict[str, Any]:
        fixed = invitee(credential(request))
        return {
            "labeller": fixed,
            "instruction": settings.instruction,
            "fps": settings.fps,
            "real_fps": settings.real_fps,
            "progress": store.progress(),
            "mine": mine(fixed or labeller),
            "agreement": store.agreement(),
            "trainer": store.meta().get("trainer_status", "unknown"),
        }

    @app.get("/api/stats")
    def stats() -> dict[str, Any]:
        return store.labeller_stats()

    @app.get("/stats")
    def stats_page() -> Any:
        return HTMLResponse(stats_html, headers={"Cache-Control": "no-store", "Content-Security-Policy":
                                                 "default-src 'self'; style-src 'unsafe-inline'; script-src 'unsafe-inline'"})

    @app.post("/api/next")
    def next_query(body: NextBody, request: Request) -> dict[str, Any]:
        acting_as(request, body.labeller)
        shown = store.next_query(body.labeller)
        if shown is None:
            return {"query": None, "progress": store.progress()}
        clips.prefetch(shown.query_id)
        for following in store.peek_next(shown.query_id, count=2):
            clips.prefetch(following)  # rendered while this one is labelled
        return {
            "query": {
                "id": shown.query_id,
                "session": shown.session,
                "index": shown.index,
                "session_size": shown.session_size,
                "session_answered": shown.session_answered,
                "left": f"/api/clip/{shown.query_id}/left",
                "right": f"/api/clip/{shown.query_id}/right",
            },
            "progress": store.progress(),
        }

    @app.get("/api/clip/{query_id}/{side}")
    def clip(query_id: int, side: Literal["left", "right"]) -> Any:
        row = store.query_row(query_id)  # NotFound -> 404
        first_on_left = not row["swapped"]
        segment = 1 if (side == "left") == first_on_left else 2
        path = clips.get(query_id, segment)
        return FileResponse(path, media_type="video/mp4", headers={"Cache-Control": "private, max-age=3600"})

    @app.post("/api/answer")
    def answer(body: AnswerBody, request: Request) -> dict[str, Any]:
        acting_as(request, body.labeller)
        stored, created = store.answer(body.query_id, body.labeller, body.choice, body.client_id, body.ms, body.replays,
                                       wait_ms=body.wait_ms)
        # The store has committed: only now is the answer acknowledged.
        return {"ok": True, "created": created, "answer": stored, "progress": store.progress(), "mine": mine(body.labeller)}

    @app.post("/api/undo")
    def undo(body: NextBody, request: Request) -> dict[str, Any]:
        acting_as(request, body.labeller)
        return {"ok": True, "query_id": store.undo(body.labeller), "progress": store.progress()}

    return app


# ---------------------------------------------------------------------- running one
def open_run(run_dir: Path, lease_s: float | None = None) -> tuple[LabelStore, Any, ServerSettings]:
    """The store, clip cache and settings of ``run_dir``'s labelling (``RUN/human/``)."""
    from reedrl.human.clips import ClipCache, RendererSpec, clip_workers

    folder = Path(run_dir) / "human"
    path = folder / "labels.sqlite"
    if not path.is_file():
        raise ServerError(f"{run_dir} has no labelling store ({path}): train it with --teacher human, or with --set human.record=true to relabel a synthetic teacher's queries")
    store = LabelStore(path)
    meta = store.meta()
    if lease_s is not None:
        store.lease_s = lease_s
    elif "lease_s" in meta:
        store.lease_s = float(meta["lease_s"])
    spec = RendererSpec(meta["task"], int(meta.get("clip_size", 256)), meta.get("episode_length"), int(meta.get("env_seed", 0)),
                        env_kwargs=meta.get("env_kwargs") or {}, quality=meta.get("clip_quality", "full"))
    fps = float(meta.get("fps", 25.0))
    # The trainer says how many cores it leaves (human.render_workers); once it has finished, all.
    training = meta.get("trainer_status", "finished") != "finished"
    workers = int(meta["render_workers"]) if training and meta.get("render_workers") else clip_workers(0, None, True)
    if spec.task.startswith("toy/"):
        workers = 0  # numpy squares, no GL: a thread of this process draws them in microseconds
    clips = ClipCache(store, folder / "clips", spec, fps, workers=workers)
    settings = ServerSettings(instruction=meta.get("instruction", ""), fps=fps, real_fps=meta.get("real_fps"))
    return store, clips, settings


FAVICON = ('<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 16 16"><rect width="7" height="12" x="0.5" y="2" '
           'rx="1" fill="#4a7bd0"/><rect width="7" height="12" x="8.5" y="2" rx="1" fill="#d0844a"/></svg>')
"""The page's icon: two clips side by side."""

_DEFAULT_PORTS = {"http": "80", "https": "443"}


def _origin(url: str) -> str:
    """An origin ``scheme://host[:port]`` in one form: lower case, the scheme's default port
    dropped; "" for an opaque one (``null``) or anything unparsable."""
    scheme, sep, rest = url.strip().lower().partition("://")
    if not sep or scheme not in _DEFAULT_PORTS or not rest or "/" in rest:
        return ""
    host, port = rest, ""
    if rest.startswith("["):  # [v6]:port
        end = rest.find("]")
        host, port = rest[: end + 1], rest[end + 2:] if rest[end + 1: end + 2] == ":" else ""
    elif rest.count(":") == 1:
        host, port = rest.split(":")
    if port == _DEFAULT_PORTS[scheme]:
        port = ""
    return f"{scheme}://{host}" + (f":{port}" if port else "")


def public_url(host: str, port: int, url: str | None = None) -> str:
    """The URL labellers open: ``url`` (``--public-url``) when given, else this machine's
    resolvable name for a wildcard host (``0.0.0.0`` opens nowhere else), else the host."""
    if url:
        return url if url.endswith("/") else url + "/"
    if host in ("0.0.0.0", "::"):
        # The first name or address another machine could use: not "localhost", not 127.x.
        candidates = [socket.getfqdn(), socket.gethostname(), *sorted(_own_addresses())]
        host = next((name for name in candidates if name and not is_loopback(name)), socket.gethostname())
    return f"http://{host if ':' not in host else f'[{host}]'}:{port}/"


def serve(run_dir: Path, host: str = "127.0.0.1", port: int = 8765, token: str | None = None,
          parent_pid: int | None = None, announce: Any = None, public: str | None = None,
          invites: dict[str, str] | None = None) -> None:
    """Run the labelling server of ``run_dir`` in the foreground until it is stopped.
    ``public``: the ``--public-url`` labellers open (its host is allowed, its origin too);
    ``invites``: labeller name -> that labeller's own token (``--invite``)."""
    require_extra()
    import uvicorn

    if not is_loopback(host) and not token:
        raise ServerError(f"--host {host} is not a loopback address: it needs a token (--token, or human.token)")
    check_port(host, port)
    store, clips, settings = open_run(run_dir)
    settings.token = token or None
    settings.invites = dict(invites or {})
    names = {host if ":" not in host else f"[{host}]"}
    if not is_loopback(host):  # what a labeller on another machine types: its name or address
        names |= {socket.gethostname(), socket.getfqdn(), *_own_addresses()}
    if public:
        parts = urllib.parse.urlsplit(public)
        if parts.scheme not in _DEFAULT_PORTS or not parts.hostname:
            raise ServerError(f"--public-url {public!r}: an http:// or https:// URL with a host, e.g. https://study.example.org/")
        names.add(parts.hostname if ":" not in parts.hostname else f"[{parts.hostname}]")
        settings.public_origins = (f"{parts.scheme}://{parts.netloc}",)
    settings.allowed_hosts = tuple(sorted(name for name in {*settings.allowed_hosts, *names} if name))
    app = create_app(store, clips, settings)
    clips.warm()
    clips.watch()
    if parent_pid is not None:
        threading.Thread(target=_exit_with_parent, args=(parent_pid,), daemon=True).start()
    if announce is not None:
        announce(host, port)
    # Where this run is served, by port (a trainer's server and a `reedrl label --port OTHER` can
    # serve one run), for a later `reedrl label RUN --port PORT` (which then prints it).
    servers = dict(store.meta().get("servers") or {})
    servers[str(port)] = {"url": public_url(host, port, public), "port": port, "pid": os.getpid()}
    store.set_meta(servers=servers)
    uvicorn.Server(uvicorn.Config(app, host=host, port=port, log_level="warning", access_log=False)).run()


def live_server(store: LabelStore, port: int) -> dict[str, Any] | None:
    """The server recorded in ``store`` on ``port`` (``{"url", "port", "pid"}``) when it still
    answers on this machine; None otherwise (none recorded, its process gone, or not listening)."""
    served = (store.meta().get("servers") or {}).get(str(port))
    if not served:
        return None
    try:
        os.kill(int(served["pid"]), 0)
    except (OSError, ValueError, KeyError):
        return None
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{int(served['port'])}/api/health", timeout=2) as response:
            return served if response.status == 200 else None
    except (OSError, ValueError):
        return None


def _own_addresses() -> set[str]:
    """This machine's IPv4 addresses by its name (what ``http://ADDRESS:PORT/`` sends as Host)."""
    try:
        return set(socket.gethostbyname_ex(socket.gethostname())[2])
    except OSError:
        return set()


def _exit_with_parent(parent_pid: int) -> None:
    """A server started by a trainer ends with it (also when the trainer is SIGKILLed)."""
    while True:
        if os.getppid() != parent_pid:
            os._exit(0)
        time.sleep(0.5)


def main(argv: list[str] | None = None) -> int:
    """``python -m reedrl.human.server RUN_DIR HOST PORT [PARENT_PID]`` (the trainer's child;
    the token comes in :data:`TOKEN_ENV`)."""
    args = sys.argv[1:] if argv is None else argv
    try:
        serve(Path(args[0]), args[1], int(args[2]), os.environ.get(TOKEN_ENV) or None,
              parent_pid=int(args[3]) if len(args) > 3 else None, public=os.environ.get(PUBLIC_URL_ENV) or None)
    except (ReedrlError, ConfigError) as exc:
        print(f"reedrl: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
