"""The sans-I/O core: bytes and times in, commands and records out.

Nothing here reads a clock, opens a file or a socket, or imports asyncio:
``lint-imports`` checks it (the contracts are in pyproject.toml).
"""
