"""Scenarios: the v1 JSON documents of the CLI and the server, as Python objects."""

from __future__ import annotations

import copy
import json
import os
from typing import Any, Mapping

from . import _native
from ._errors import ScenarioError


def presets() -> list[str]:
    """The names of the built-in presets (``coopsim presets``)."""
    return list(_native.preset_names())


def preset_info(name: str) -> dict:
    """A preset's ``{"name", "title", "description", "scenario"}``."""
    return json.loads(_native.preset(name))


class Scenario:
    """A scenario of format v1 (see the README's "Scenario format v1"; all SI units).

    Build one with :meth:`preset`, :meth:`load`, :meth:`from_json` or :meth:`from_dict`;
    each checks the document's structure at once and raises :class:`ScenarioError`
    (with ``.field``, the JSON pointer) as the CLI would. The checks that need the
    models (inertias, the grasp, inverse kinematics) run when it is compiled:
    :meth:`check`, :func:`coopsim.run` or :class:`coopsim.Simulation`.
    """

    __slots__ = ("_doc",)

    def __init__(self, doc: Mapping[str, Any]):
        if isinstance(doc, Scenario):
            doc = doc._doc
        if not isinstance(doc, Mapping):
            raise TypeError(f"a scenario is a dict, got {type(doc).__name__}")
        doc = dict(doc)
        if "scenario" in doc and "arms" not in doc:
            doc = dict(doc["scenario"])  # the fixtures' {"scenario": ..., "expected": ...}
        _native.check_scenario(_dumps(doc))
        self._doc = copy.deepcopy(doc)

    @classmethod
    def preset(cls, name: str) -> "Scenario":
        """The built-in preset ``name`` (see :func:`coopsim.presets`)."""
        try:
            info = json.loads(_native.preset(name))
        except ValueError as e:
            raise ScenarioError(str(e), "/preset") from None
        return cls(info["scenario"])

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> "Scenario":
        return cls(doc)

    @classmethod
    def from_json(cls, text: str) -> "Scenario":
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as e:
            raise ScenarioError(f"invalid JSON: {e}", "") from None
        if not isinstance(doc, dict):
            raise ScenarioError("a scenario is a JSON object", "")
        return cls(doc)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Scenario":
        """Reads a scenario file; each arm's ``urdf_file`` is read relative to the file's
        folder, as ``coopsim run FILE`` does."""
        path = os.fspath(path)
        try:
            with open(path, encoding="utf-8") as f:
                text = f.read()
        except OSError as e:
            raise ScenarioError(f"cannot read {path}: {e}", "") from None
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as e:
            raise ScenarioError(f"invalid JSON: {e}", "") from None
        if isinstance(doc, dict) and "scenario" in doc and "arms" not in doc:
            doc = doc["scenario"]
        if isinstance(doc, dict):
            _read_urdf_files(doc, os.path.dirname(path))
        return cls(doc)

    def with_overrides(self, overrides: Mapping[str, Any]) -> "Scenario":
        """A copy with fields replaced by JSON pointer, as the job service's preset
        overrides: ``s.with_overrides({"/object/mass": 3.0, "/sim/duration": 2.0})``."""
        text = _native.apply_overrides(_dumps(self._doc), _dumps(dict(overrides)))
        return Scenario(json.loads(text))

    def check(self) -> "Scenario":
        """Compiles the scenario as a run would (every check); returns it, or raises
        :class:`ScenarioError`."""
        _native.compile_scenario(self.to_json())
        return self

    def to_dict(self) -> dict:
        """The document (a deep copy)."""
        return copy.deepcopy(self._doc)

    def to_json(self, indent: int | None = None) -> str:
        return _dumps(self._doc, indent)

    @property
    def name(self) -> str | None:
        return self._doc.get("name")

    def __getitem__(self, key: str):
        return copy.deepcopy(self._doc[key])

    def __eq__(self, other) -> bool:
        return isinstance(other, Scenario) and self._doc == other._doc

    def __repr__(self) -> str:
        arms = [a.get("model") if isinstance(a.get("model"), str) else "custom" for a in self._doc.get("arms", [])]
        sim = self._doc.get("sim", {})
        return f"Scenario(name={self.name!r}, arms={arms}, duration={sim.get('duration')!r}, dt={sim.get('dt')!r})"


def _dumps(doc, indent=None) -> str:
    # allow_nan=False: JSON has no NaN; the core would refuse it with a worse message.
    try:
        return json.dumps(doc, indent=indent, allow_nan=False)
    except ValueError as e:
        raise ScenarioError(f"not valid JSON: {e} (NaN and infinities are not numbers in JSON)", "") from None
    except TypeError as e:
        raise ScenarioError(f"not valid JSON: {e}", "") from None


def _read_urdf_files(doc: dict, folder: str) -> None:
    for i, arm in enumerate(doc.get("arms") or []):
        model = arm.get("model") if isinstance(arm, dict) else None
        if not isinstance(model, dict) or "urdf_file" not in model:
            continue
        file = model.pop("urdf_file")
        path = os.path.join(folder, str(file))
        try:
            with open(path, encoding="utf-8") as f:
                text = f.read()
        except OSError as e:
            raise ScenarioError(f"/arms/{i}/model/urdf_file: cannot read {path}: {e}", f"/arms/{i}/model/urdf_file") from None
        if "urdf" in model or "builtin" in model:
            raise ScenarioError(
                f'/arms/{i}/model: give one of "urdf", "urdf_file" or "builtin", not several', f"/arms/{i}/model"
            )
        model["urdf"] = text


def as_scenario(s) -> Scenario:
    """A Scenario from a Scenario, a dict, a path or a preset name."""
    if isinstance(s, Scenario):
        return s
    if isinstance(s, Mapping):
        return Scenario(s)
    if isinstance(s, (str, os.PathLike)):
        p = os.fspath(s)
        if os.path.exists(p):
            return Scenario.load(p)
        if p in presets():
            return Scenario.preset(p)
        raise ScenarioError(f"{p!r} is neither a file nor a preset; presets: {', '.join(presets())}", "")
    raise TypeError(f"a scenario is a Scenario, a dict, a file path or a preset name, got {type(s).__name__}")
