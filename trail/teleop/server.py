"""The teleoperation page's server: aiohttp on 127.0.0.1, one websocket, and the real-time control loop.

Every request passes `guard.Guard` first (its own Host and Origin, the run's token) or is answered 403.

The page sends commands as JSON whenever its keys or gamepad change; every control period (50 ms on the
Jaco, 100 ms on the Sawyer) the loop steps the session with the latest command and sends each page one
binary message: a 4-byte big-endian header length, the JSON header (step, success, return, the command's
sequence number, ...) and the operator's view as a JPEG. The env lives on one thread of its own.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import json
import statistics
import struct
from collections.abc import Callable
from importlib import resources
from typing import Any

import cv2
import numpy as np
from aiohttp import WSMsgType, web

from trail.teleop.commands import KEY_HELP, KEYS, Command
from trail.teleop.guard import COOKIE, Guard
from trail.teleop.session import DONE, READY, RUNNING, TeleopSession

HOST = "127.0.0.1"  # loopback only: the page drives a robot and writes datasets
JPEG_QUALITY = 90
LATENCY_WINDOW = 500  # the page's latest key-to-frame figures kept for the summary


def encode_frame(header: dict[str, Any], view: np.ndarray) -> bytes:
    """One page message: header length, JSON header, JPEG of the RGB `view`."""
    ok, jpeg = cv2.imencode(".jpg", np.ascontiguousarray(view[:, :, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise RuntimeError("JPEG encoding of the view failed")
    text = json.dumps(header).encode()
    return struct.pack(">I", len(text)) + text + jpeg.tobytes()


def decode_frame(message: bytes) -> tuple[dict[str, Any], bytes]:
    """The header and JPEG bytes of a page message (what the page's script does, for tests and tools)."""
    (length,) = struct.unpack(">I", message[:4])
    return json.loads(message[4 : 4 + length]), message[4 + length :]


def page_html() -> str:
    """The page, with the key bindings filled in from `commands` so the help and the handlers agree."""
    template = resources.files("trail.teleop").joinpath("page.html").read_text()
    return template.replace("/*KEYS*/", json.dumps(KEYS)).replace("/*KEY_HELP*/", json.dumps(KEY_HELP))


class TeleopServer:
    """Serves the page and steps `session` in real time while a page is connected and the episode runs."""

    def __init__(
        self,
        session: TeleopSession,
        env_thread: concurrent.futures.ThreadPoolExecutor,
        port: int,
        *,
        token: str | None,
        extra_command: Callable[[], Command] | None = None,
        on_done: Callable[[dict[str, float]], Any] | None = None,
    ):
        self.session, self.env_thread, self.port = session, env_thread, port
        self.guard = Guard(port, token)
        self.extra_command = extra_command  # a SpaceMouse, read on its own thread
        self.on_done = on_done
        self.sockets: set[web.WebSocketResponse] = set()
        self.command, self.seq = Command(), 0
        self.latencies: list[float] = []
        self.late_steps = 0  # control steps that started more than one period late
        self.finished = asyncio.Event()
        self.error: BaseException | None = None
        self._wake = asyncio.Event()
        self.app = web.Application(middlewares=[self._check])
        self.app.add_routes(
            [web.get("/", self._page), web.get("/ws", self._websocket), web.get("/status", self._status)]
        )

    @property
    def url(self) -> str:
        """The page's address, with the token that lets it in."""
        token = self.guard.token
        return f"http://{HOST}:{self.port}/" + (f"?token={token}" if token is not None else "")

    def latency_summary(self) -> dict[str, float]:
        """Median and 95th percentile of the page's key-to-frame latencies (ms), and how many were measured."""
        if not self.latencies:
            return {"count": 0}
        ordered = sorted(self.latencies)
        p95 = ordered[min(len(ordered) - 1, round(0.95 * (len(ordered) - 1)))]
        return {"count": len(ordered), "median_ms": round(statistics.median(ordered), 1), "p95_ms": round(p95, 1)}

    async def _call(self, function: Callable[..., Any], *args: Any) -> Any:
        return await asyncio.get_running_loop().run_in_executor(self.env_thread, function, *args)

    def _header(self) -> dict[str, Any]:
        return {**self.session.status(), "seq": self.seq, "late_steps": self.late_steps,
                "latency": self.latency_summary()}  # fmt: skip

    def _frame(self, extra: dict[str, Any] | None = None) -> bytes:
        """Runs on the env thread: the session's view and status as one page message."""
        return encode_frame({**self._header(), **(extra or {})}, self.session.view())

    def _step(self, command: Command) -> bytes:
        self.session.step(command)
        return self._frame()

    async def _broadcast(self, message: bytes) -> None:
        for socket in list(self.sockets):
            with contextlib.suppress(ConnectionError, RuntimeError):
                await socket.send_bytes(message)

    # ---- routes ---------------------------------------------------------------------------------------------
    @web.middleware
    async def _check(self, request: web.Request, handler: Callable[[web.Request], Any]) -> web.StreamResponse:
        """403 for a request the guard refuses; the page, let in by ?token=, gets the token as a cookie."""
        reason = self.guard.refusal(request.headers.get("Host"), request.headers.get("Origin"),
                                    request.query.get("token"), request.cookies.get(COOKIE))  # fmt: skip
        if reason is not None:
            return web.Response(status=403, text=f"403 Forbidden: {reason}\n")
        response = await handler(request)
        if request.path == "/" and self.guard.token is not None:  # same-site only: no other site's request sends it
            response.set_cookie(COOKIE, self.guard.token, httponly=True, samesite="Strict", path="/")
        return response

    async def _page(self, request: web.Request) -> web.Response:
        return web.Response(text=page_html(), content_type="text/html")

    async def _status(self, request: web.Request) -> web.Response:
        return web.json_response(await self._call(self._header))

    async def _websocket(self, request: web.Request) -> web.WebSocketResponse:
        socket = web.WebSocketResponse(heartbeat=5.0)
        await socket.prepare(request)
        self.sockets.add(socket)
        await socket.send_bytes(await self._call(self._frame))
        try:
            async for message in socket:
                if message.type == WSMsgType.TEXT:
                    await self._handle(message.data, socket)
        finally:
            self.sockets.discard(socket)
            if not self.sockets:  # the tab closed (or the network dropped): hold the episode where it is
                await self._call(self.session.pause, "the page was closed")
                self.command, self.seq = Command(), 0  # a new page counts its commands from 1
        return socket

    async def _handle(self, text: str, socket: web.WebSocketResponse) -> None:
        try:
            message = json.loads(text)
            kind = message["type"]
        except (ValueError, KeyError, TypeError):
            return  # not from the page: ignored
        if kind == "command":
            with contextlib.suppress(ValueError, TypeError):
                self.command, self.seq = Command.parse(message), int(message.get("seq", self.seq))
                self._wake.set()
            return
        if kind == "ping":  # answered at once with the current frame: the page's transport-and-draw time
            with contextlib.suppress(ValueError, TypeError):
                await socket.send_bytes(await self._call(self._frame, {"pong": int(message["id"])}))
            return
        if kind == "latency":
            with contextlib.suppress(ValueError, TypeError):
                self.latencies = [*self.latencies[-LATENCY_WINDOW + 1 :], float(message["ms"])]
            return
        session = self.session
        actions = {"pause": session.pause, "resume": session.resume, "restart": session.restart,
                   "discard": session.discard, "keep": session.keep}  # fmt: skip
        if kind not in actions:
            return
        await self._call(actions[kind])
        self._wake.set()
        await self._broadcast(await self._call(self._frame))
        if session.state == DONE:
            await self._finish()

    async def _finish(self) -> None:
        try:
            if self.on_done is not None:
                await self._call(self.on_done, self.latency_summary())
        except BaseException as error:  # reported by the command line, after the page is told
            self.error = error
        await self._broadcast(await self._call(self._frame))
        self.finished.set()

    # ---- the control loop -----------------------------------------------------------------------------------
    async def control_loop(self) -> None:
        """Step at the control rate while a page is connected and the episode runs; never catch up in a burst."""
        loop = asyncio.get_running_loop()
        period = self.session.period
        deadline = loop.time()
        while not self.finished.is_set():
            if not self.sockets or not self._should_step():
                self._wake.clear()
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._wake.wait(), timeout=0.2)
                deadline = loop.time()
                continue
            command = self.command
            if self.extra_command is not None:
                command = command.plus(self.extra_command())
            await self._broadcast(await self._call(self._step, command))
            deadline += period
            delay = deadline - loop.time()
            if delay < -period:
                self.late_steps += 1
                deadline = loop.time()
            await asyncio.sleep(max(delay, 0.0))

    def _loop_ended(self, task: asyncio.Task) -> None:
        """A control loop that fails ends the session (the command line reports it) rather than freezing it."""
        if not task.cancelled() and task.exception() is not None:
            self.error = task.exception()
            self.finished.set()

    def _should_step(self) -> bool:
        """Running episodes step; a ready one starts with the first command that moves or grips."""
        state = self.session.state
        if state == RUNNING:
            return True
        moving = self.command != Command() or (self.extra_command is not None and self.extra_command() != Command())
        return state == READY and moving

    async def serve(self) -> None:
        """Bind (OSError if the port is taken), run until the session is done, then stop."""
        runner = web.AppRunner(self.app, access_log=None)
        await runner.setup()
        try:
            # SO_REUSEADDR: a session restarted at once binds over its old connections' TIME_WAIT; a port
            # another process listens on is still refused.
            site = web.TCPSite(runner, HOST, self.port, reuse_address=True)
            await site.start()
            loop_task = asyncio.create_task(self.control_loop())
            loop_task.add_done_callback(self._loop_ended)
            await self.finished.wait()
            await asyncio.sleep(0.5)  # the pages get their last frame
            loop_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await loop_task
        finally:
            for socket in list(self.sockets):
                await socket.close()
            await runner.cleanup()
