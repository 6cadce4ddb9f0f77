"""Optional dependencies: which extra of ``moderl_ocp`` brings which module.

``pip install moderl_ocp`` installs the core (CasADi, NumPy, SciPy, Gymnasium): solving,
MPC, exported models and the environments. The rest comes with extras:

* ``learn`` — TensorFlow, GPflow, TensorFlow Probability: training the dynamics model, the
  ModeRL loop (``moderl-ocp run``, ``demo``);
* ``plot`` — matplotlib: figures (``moderl-ocp plot``, ``rollout``, env rendering);
* ``sweep`` — Ray (with ``learn`` and ``plot``): ``moderl-ocp sweep``;
* ``interop`` — do-mpc (``examples/do_mpc_client.py``);
* ``all`` — every extra above.

:func:`require` imports a module of an extra or raises :class:`MissingExtraError`, whose
message is one line naming the extra and the pip command.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Sequence
from types import ModuleType

#: extra -> the top-level modules it installs (and the code imports)
EXTRAS: dict[str, tuple[str, ...]] = {
    "learn": ("tensorflow", "tf_keras", "tensorflow_probability", "gpflow", "tqdm"),
    "plot": ("matplotlib",),
    "sweep": ("ray",),
    "interop": ("do_mpc",),
}
#: extras that install others too (pyproject.toml: ``sweep = ["moderl_ocp[learn,plot]", ...]``)
INCLUDES: dict[str, tuple[str, ...]] = {"sweep": ("learn", "plot")}
#: what each extra is for, as the messages say it
PURPOSES: dict[str, str] = {
    "learn": "training the dynamics model",
    "plot": "figures",
    "sweep": "sweeps with Ray",
    "interop": "the do-mpc client",
}
#: the extras each CLI command needs, checked before the command starts
COMMAND_EXTRAS: dict[str, tuple[str, ...]] = {
    "run": ("learn", "plot"),
    "demo": ("learn", "plot"),
    "sweep": ("sweep",),
    "plot": ("plot",),
    "rollout": ("plot",),
}


class MissingExtraError(ModuleNotFoundError):
    """A module of an optional extra is not installed; the message says how to install it.

    Attributes:
        extras: the extras to install (one, or several when a command needs more).
    """

    def __init__(
        self, extras: str | Sequence[str], modules: str | Sequence[str], what: str | None = None
    ) -> None:
        self.extras = (extras,) if isinstance(extras, str) else tuple(extras)
        modules = (modules,) if isinstance(modules, str) else tuple(modules)
        needs = f"{what} needs" if what else f"{PURPOSES[self.extras[0]]} needs"
        quoted = [f"'{e}'" for e in self.extras]
        names = quoted[0] if len(quoted) == 1 else f"{', '.join(quoted[:-1])} and {quoted[-1]}"
        plural = "extras" if len(self.extras) > 1 else "extra"
        verb = "are" if len(modules) > 1 else "is"
        super().__init__(
            f"{needs} the {names} {plural} ({', '.join(modules)} {verb} not installed): "
            f"pip install 'moderl_ocp[{','.join(self.extras)}]'",
            name=modules[0],
        )


def extra_of(module: str) -> str | None:
    """The extra that installs ``module`` (its top-level package), or None."""
    if not isinstance(module, str):
        raise TypeError(f"module must be a module name (str); got {type(module).__name__}")
    top = module.split(".", 1)[0]
    for extra, modules in EXTRAS.items():
        if top in modules:
            return extra
    return None


def _check_extra(extra: str) -> None:
    if extra not in EXTRAS:
        raise ValueError(f"extra must be one of {sorted(EXTRAS)}; got {extra!r}")


def require(module: str, extra: str, what: str | None = None) -> ModuleType:
    """Import ``module`` (of ``extra``); :class:`MissingExtraError` when it is missing.

    Args:
        module: the module to import, e.g. ``"gpflow"``.
        extra: the extra that installs it, one of :data:`EXTRAS`.
        what: what needs it, for the message (default: the extra's purpose).
    """
    _check_extra(extra)
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as err:
        missing = err.name or module
        if extra_of(missing) is None and missing.split(".")[0] != module.split(".")[0]:
            raise  # a missing module of the core install: not this extra's business
        raise MissingExtraError(extra, missing, what) from None


def missing_modules(extra: str) -> list[str]:
    """The modules of ``extra`` (and of the extras it includes) that are not installed,
    found without importing them."""
    _check_extra(extra)
    modules = [m for e in (*INCLUDES.get(extra, ()), extra) for m in EXTRAS[e]]
    return [m for m in modules if importlib.util.find_spec(m) is None]


def check_extras(extras: Sequence[str], what: str) -> None:
    """:class:`MissingExtraError` naming every one of ``extras`` that is not fully installed
    (checked without importing anything)."""
    missing = {extra: missing_modules(extra) for extra in extras}
    missing = {extra: modules for extra, modules in missing.items() if modules}
    missing_set = {m for modules in missing.values() for m in modules}
    if missing:
        # one module per extra (and per extra it includes): "tensorflow, matplotlib, ray"
        groups = [EXTRAS[g] for e in missing for g in (*INCLUDES.get(e, ()), e)]
        first = [next(m for m in g if m in missing_set) for g in groups if set(g) & missing_set]
        raise MissingExtraError(list(missing), list(dict.fromkeys(first)), what)


def missing_extra_message(err: BaseException) -> str | None:
    """The one-line install hint for an ImportError of an extra's module, else None."""
    if isinstance(err, MissingExtraError):
        return str(err)
    if isinstance(err, ModuleNotFoundError) and err.name:
        extra = extra_of(err.name)
        if extra is not None:
            return str(MissingExtraError(extra, err.name.split(".")[0]))
    return None
