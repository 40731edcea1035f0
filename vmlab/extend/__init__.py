"""Research code plugged into the engine: the user's own radius schedules, merge kernels and MIS
heuristics, each a function in the user's own file, named `module:function` or
`path/to/file.py:function` on the CLI, in the Python API and in experiment configs
(docs/extending.md).

This module finds such a function and says clearly why it cannot: a module that does not import
(its own error, naming the file and line), a missing attribute (with the functions the module does
have), something that is not callable. What each kind of extension must look like is checked by
its own module here.
"""

import importlib
import importlib.util
import inspect
import os
import sys
import traceback

from ..errors import VmlabError


def is_reference(text):
    """Whether `text` names user code (`module:function`, `file.py:function`) rather than one of
    vmlab's built-in names, which never hold a colon."""
    return isinstance(text, str) and ":" in text


def load_function(reference, what, key):
    """The callable that `reference` ("module:function" or "path/to/file.py:function") names.

    what: what the function is for ("radius schedule"), key: the flag or config key that gave
    it ("--schedule"), both for the error a user meets."""
    where, sep, name = reference.rpartition(":")
    if not sep or not where or not name.isidentifier():
        raise VmlabError(
            f"{key} {reference!r}: a {what} of your own is named module:function or "
            "path/to/file.py:function"
        )
    module = _import(where, reference, what, key)
    func = getattr(module, name, None)
    if func is None:
        have = sorted(n for n, v in vars(module).items() if callable(v) and not n.startswith("_"))
        raise VmlabError(
            f"{key} {reference!r}: {_origin(module)} has no {name!r}; its functions: "
            f"{', '.join(have) or 'none'}"
        )
    if not callable(func):
        raise VmlabError(
            f"{key} {reference!r}: {name} in {_origin(module)} is not a function but "
            f"{type(func).__name__} {func!r} (a {what} is a function)"
        )
    return func


def _import(where, reference, what, key):
    try:
        if where.endswith(".py") or os.sep in where or "/" in where:
            path = os.path.abspath(os.path.expanduser(where))
            if not os.path.isfile(path):
                raise VmlabError(f"{key} {reference!r}: no file {path} (the {what}'s module)")
            name = "vmlab_user_" + os.path.splitext(os.path.basename(path))[0]
            spec = importlib.util.spec_from_file_location(name, path)
            module = importlib.util.module_from_spec(spec)
            sys.modules[name] = module  # numba's cache and pickling find the module by name
            spec.loader.exec_module(module)
            return module
        return importlib.import_module(where)
    except VmlabError:
        raise
    except ModuleNotFoundError as e:
        if e.name and where.startswith(e.name):
            raise VmlabError(
                f"{key} {reference!r}: no module {e.name!r} on the Python path (run from the "
                "folder that holds it, add it to PYTHONPATH, or name the file: "
                f"path/to/{where.replace('.', '/')}.py:{reference.rpartition(':')[2]})"
            ) from None
        raise VmlabError(
            f"{key} {reference!r}: the {what}'s module does not import: {_last_frame(e)}"
        ) from None
    except Exception as e:
        raise VmlabError(
            f"{key} {reference!r}: the {what}'s module does not import: {_last_frame(e)}"
        ) from None


def _last_frame(error):
    """The error and where in the user's file it was raised: 'File F, line N: Type: message'."""
    frames = traceback.extract_tb(error.__traceback__)
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    user = [f for f in frames if not os.path.abspath(f.filename).startswith(here)]
    if isinstance(error, SyntaxError) and error.filename:
        return f"{error.filename}, line {error.lineno}: SyntaxError: {error.msg}"
    where = f"{user[-1].filename}, line {user[-1].lineno}: " if user else ""
    return f"{where}{type(error).__name__}: {error}"


def _origin(module):
    try:
        return f"{module.__name__} ({inspect.getfile(module)})"
    except TypeError:
        return module.__name__
