"""A real small file system for disk-full tests: a tmpfs mounted for one test."""

import contextlib
import os
import subprocess

import pytest


@contextlib.contextmanager
def small_tmpfs(path, size_bytes, *, read_only=False):
    """
    Mount a tmpfs of ``size_bytes`` at ``path`` for the ``with`` block.

    Skips the test, saying why, where mounting is not permitted (not root,
    no CAP_SYS_ADMIN in a container).
    """
    os.makedirs(path, exist_ok=True)
    options = f'size={int(size_bytes)}' + (',ro' if read_only else '')
    done = subprocess.run(
        ['mount', '-t', 'tmpfs', '-o', options, 'tmpfs', str(path)],
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here (needs root): {done.stderr.strip()}')
    try:
        yield path
    finally:
        subprocess.run(['umount', '-l', str(path)], capture_output=True)


def free_bytes(path):
    stat = os.statvfs(path)
    return stat.f_bavail * stat.f_frsize


def fill(path, leave_bytes, name='filler'):
    """Write a file into ``path`` so that about ``leave_bytes`` stay free; return its path."""
    filler = os.path.join(path, name)
    size = max(free_bytes(path) - int(leave_bytes), 0)
    with open(filler, 'wb') as stream:
        stream.write(b'\0' * size)
    return filler
