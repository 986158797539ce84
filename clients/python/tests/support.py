"""Shared by the client's tests: the client's modules on the path, the Rust binaries."""

import os
import shutil
import subprocess
import sys
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
CLIENT = os.path.dirname(HERE)
REPO = os.path.dirname(os.path.dirname(CLIENT))
sys.path.insert(0, CLIENT)


def bin_dir():
    """Where the workspace's release binaries are: $GPC_BIN_DIR, else $CARGO_TARGET_DIR/release,
    else target/release of the repository."""
    if os.environ.get("GPC_BIN_DIR"):
        return os.environ["GPC_BIN_DIR"]
    target = os.environ.get("CARGO_TARGET_DIR") or os.path.join(REPO, "target")
    if not os.path.isabs(target):
        target = os.path.join(REPO, target)
    return os.path.join(target, "release")


def rust_binary(name):
    """Path of a workspace binary. Missing: a failure with the build command when
    GPC_REQUIRE_BINARIES=1 (as in .ci/run), otherwise the test is skipped with it."""
    path = os.path.join(bin_dir(), name)
    if os.path.isfile(path):
        return path
    message = (
        f"{path} not found: build it with `cargo build --release --workspace` "
        "(or set GPC_BIN_DIR)"
    )
    if os.environ.get("GPC_REQUIRE_BINARIES") == "1":
        raise AssertionError(message)
    raise unittest.SkipTest(message)


def unique_channel(test):
    """A channel no other test (or run) uses."""
    import time

    return f"pytest/{test}-{os.getpid()}-{time.monotonic_ns() % 1_000_000_000}"


def run(cmd, timeout=120):
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def have(module):
    try:
        __import__(module)
        return True
    except ImportError:
        return False


__all__ = ["REPO", "CLIENT", "rust_binary", "unique_channel", "run", "have", "shutil"]
