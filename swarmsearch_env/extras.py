"""What to install when an optional dependency (one of the package's extras) is missing.

The extras are defined in ``pyproject.toml``; swarmsearch is installed from a
checkout (it is not on the package index), so the install command is
``pip install -e ".[EXTRA]"`` run in the checkout's folder.
"""

from __future__ import annotations

# top-level module -> the extra that brings it
EXTRA_OF = {
    "stable_baselines3": "rl",
    "torch": "rl",
    "supersuit": "rl",
    "ray": "ray",
    "mpe2": "bench",
    "vmas": "bench",
}


def install_hint(extra: str) -> str:
    """The command that installs extra ``extra`` (from a checkout of swarmsearch); for the
    rl extra, the CPU build of torch first (the public index's default is a CUDA build of
    several GB)."""
    hint = f'pip install -e ".[{extra}]" (in the folder of your swarmsearch checkout)'
    if extra == "rl":
        hint = ('pip install torch --index-url https://download.pytorch.org/whl/cpu, then '
                + hint + " (without the first, pip fetches a CUDA torch of several GB)")
    return hint


def missing_extra(what: str, exc: ImportError) -> ModuleNotFoundError:
    """The error to raise when ``what`` cannot import an optional dependency (``exc``)."""
    module = (exc.name or "").partition(".")[0]
    extra = EXTRA_OF.get(module)
    if extra is None:
        return ModuleNotFoundError(f"{what} needs {module or exc}, which is not installed",
                                   name=exc.name)
    return ModuleNotFoundError(
        f"{what} needs the '{extra}' extra ({module} is not installed): {install_hint(extra)}",
        name=exc.name)
