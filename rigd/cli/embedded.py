"""The built-in simulated rig: ``rigd sim`` in a child process, on a real pty."""

from __future__ import annotations

import asyncio
import sys

from rigd.errors import LinkError

START_TIMEOUT_S = 15.0


class EmbeddedSim:
    def __init__(self, proc: asyncio.subprocess.Process, path: str) -> None:
        self.proc = proc
        self.path = path

    @classmethod
    async def start(cls, config_path: str | None) -> EmbeddedSim:
        args = [sys.executable, "-m", "rigd", "sim", "--lifeline"]
        if config_path:
            args += ["--config", config_path]
        proc = await asyncio.create_subprocess_exec(
            *args, stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE
        )
        assert proc.stdout is not None
        try:
            line = await asyncio.wait_for(proc.stdout.readline(), START_TIMEOUT_S)
        except TimeoutError:
            line = b""
        text = line.decode(errors="replace").strip()
        if not text.startswith("PORT "):
            proc.kill()
            await proc.wait()
            raise LinkError(f"the built-in simulated rig did not start ({text or 'no output'})")
        return cls(proc, text.split(" ", 1)[1])

    async def stop(self) -> None:
        if self.proc.returncode is None:
            if self.proc.stdin is not None:
                self.proc.stdin.close()  # the lifeline: the child exits on EOF
            try:
                await asyncio.wait_for(self.proc.wait(), 5.0)
            except TimeoutError:
                self.proc.kill()
                await self.proc.wait()
