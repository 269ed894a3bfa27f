"""``POST /localise``'s work: read the body, locate the batch, render the reply.

A body is read with orjson and checked field by field into the columns of an
:class:`~localisation.batch.ObservationBatch` (:func:`read`): a thousand observations in a few
milliseconds, where pydantic's model of each observation took ~130 ms (one or two
observations, the common request, become :class:`Observation` objects directly, which is
quicker at that size). The fast reader only
ever accepts: a body it does not take as it is (anything :class:`LocaliseIn` would refuse, and
the odd one it would accept, such as numbers given as strings) is validated by pydantic as
before (:func:`~app.service.api.bodies.parse`), so a bad body gets the same 422 with the same
errors, and :class:`LocaliseIn` stays the documented request schema.

The localiser then takes the whole batch at once (:func:`localisation.localisers.locate_batch`),
and the reply is rendered with orjson. Where this runs (the event loop, a thread, a process of
its own) is :mod:`app.service.api.localise_worker`'s choice.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import orjson
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError

from app.service.api.bodies import parse
from app.service.api.errors import json_safe
from app.service.api.schemas import (
    MAX_CLOUD_POINTS,
    MAX_OBSERVATIONS,
    LocaliseIn,
    MethodName,
    ObservationIn,
)
from app.service.perception import estimate_view, uncertainty_view
from localisation.batch import FIELDS, POSES, ObservationBatch, empty_batch
from localisation.localisers import BatchResult, locate_batch
from localisation.observation import CAMERAS, DEFAULT_RADIUS, Observation
from localisation.registry import MethodRegistry, NotTrained, UnknownMethod

Reply = tuple[int, Any]  # (200, JSON bytes) | (422, errors) | (400/409/503, message)
Body = tuple[str, ObservationBatch | list[Observation]]  # (method, observations)

_TOP = frozenset(LocaliseIn.model_fields)
_OBSERVATION = frozenset(ObservationIn.model_fields)
_METHODS = frozenset(m.value for m in MethodName)
ONE_BY_ONE_MAX = 2  # observations: so few are read and located as Observations, not arrays
_NUMBERS = frozenset("bif")  # bool, int, float: LocaliseIn takes them as floats, as numpy does


def compute(registry: MethodRegistry, raw: bytes) -> Reply:
    """The reply to a ``/localise`` body: G for each observation with its ``method``, an
    unusable observation with its reason."""
    body = read_or_refuse(raw)
    return body if isinstance(body[0], int) else answer(registry, *body)


def read_or_refuse(raw: bytes) -> Body | Reply:
    """The body as ``(method, batch)``, or a 422 reply with pydantic's errors."""
    body = read(raw)
    if body is not None:
        return body
    try:
        model = parse(LocaliseIn, raw)
    except RequestValidationError as e:
        return 422, [_small(err) for err in e.errors()]
    observations = [observation(o) for o in model.observations]
    if len(observations) <= ONE_BY_ONE_MAX:
        return model.method.value, observations
    return model.method.value, ObservationBatch.from_observations(observations)


def answer(
    registry: MethodRegistry, method: str, observations: ObservationBatch | list[Observation]
) -> Reply:
    """The reply for a body read: the method's G per observation, rendered, or why not."""
    try:
        localiser = registry.get(method)
    except NotTrained as e:
        return 409, str(e)
    except UnknownMethod as e:  # the schema lists the methods; kept for a stale registry
        return 400, str(e)
    if isinstance(observations, list):
        results = [estimate_view(localiser.locate(o)) for o in observations]
    else:
        results = _views(locate_batch(localiser, observations))
    return 200, orjson.dumps({"method": method, "results": results})


def _views(result: BatchResult) -> list[dict]:
    """Each row as :func:`~app.service.perception.estimate_view` shows a result."""
    views: list[dict] = [{"g": g} for g in result.g.tolist()]
    if result.covariance is not None:
        for i, view in enumerate(views):
            view.update(uncertainty_view(result.covariance_of(i)))
    for i, why in result.reasons.items():
        views[i] = {"error": why}
    return views


def read(raw: bytes) -> Body | None:
    """A body that :class:`LocaliseIn` validates, as ``(method, batch)`` with the values it
    would give; None for any other (and for a few it would take: numbers as strings)."""
    try:
        data = orjson.loads(raw)
    except orjson.JSONDecodeError:
        return None
    if type(data) is not dict or data.keys() != _TOP:
        return None
    method, items = data["method"], data["observations"]
    if type(method) is not str or method not in _METHODS:
        return None
    if type(items) is not list or not 1 <= len(items) <= MAX_OBSERVATIONS:
        return None
    if not all(type(o) is dict and o.keys() <= _OBSERVATION for o in items):
        return None
    if len(items) <= ONE_BY_ONE_MAX:
        observations = [_observation(o) for o in items]
        return None if any(o is None for o in observations) else (method, observations)
    batch = empty_batch(len(items))
    for name in FIELDS:
        if not _column(batch, name, [o.get(name) for o in items]):
            return None
    radius = _numbers([o.get("radius", DEFAULT_RADIUS) for o in items], (len(items),))
    if radius is None:
        return None
    batch.radius[:] = radius
    for cam in CAMERAS:
        clouds = batch.clouds[cam]
        for i, o in enumerate(items):
            cloud = o.get(f"cloud_{cam}")
            if cloud is not None:
                clouds[i] = _cloud(cloud)
                if clouds[i] is None:
                    return None
    return method, batch


def _observation(item: dict) -> Observation | None:
    """One observation of the body as :func:`observation` makes it, or None (see :func:`read`)."""
    fields: dict[str, Any] = dict.fromkeys(FIELDS)
    for name in FIELDS:
        value = item.get(name)
        if value is not None:
            fields[name] = _numbers(value, (4, 4) if name in POSES else (3,))
            if fields[name] is None:
                return None
    radius = item.get("radius", DEFAULT_RADIUS)
    if not (type(radius) in (int, bool) or (type(radius) is float and math.isfinite(radius))):
        return None
    for cam in CAMERAS:
        cloud = item.get(f"cloud_{cam}")
        if cloud is not None:
            fields[f"cloud_{cam}"] = _cloud(cloud)
            if fields[f"cloud_{cam}"] is None:
                return None
    return Observation(**fields, radius=float(radius))


def _cloud(value: object) -> np.ndarray | None:
    """A cloud given (not null) as ``(M, 3)`` float64, or None if it is not one."""
    if type(value) is not list or len(value) > MAX_CLOUD_POINTS:
        return None
    return _numbers(value, (len(value), 3)) if value else np.zeros((0, 3))


def _column(batch: ObservationBatch, name: str, values: list) -> bool:
    """Fill field ``name`` from the rows' values (None: not given); False if one is not
    ``shape`` finite numbers."""
    shape = (4, 4) if name in POSES else (3,)
    missing = values.count(None)
    if missing == len(values):
        return True
    rows = slice(None) if missing == 0 else [i for i, v in enumerate(values) if v is not None]
    given = values if missing == 0 else [values[i] for i in rows]
    arr = _numbers(given, (len(given), *shape))
    if arr is None:
        return False
    batch.arrays[name][rows] = arr
    batch.given[name][rows] = True
    return True


def _numbers(values: list, shape: tuple[int, ...]) -> np.ndarray | None:
    """``values`` as float64 of ``shape``, or None if they are not all finite JSON numbers
    (or booleans) nested to that shape."""
    try:
        arr = np.array(values)
    except (ValueError, TypeError, OverflowError):  # ragged, or an integer beyond 64 bits
        return None
    if arr.shape != shape or arr.dtype.kind not in _NUMBERS:
        return None
    arr = arr.astype(np.float64, copy=False)
    return arr if np.isfinite(arr).all() else None


def observation(o: ObservationIn) -> Observation:
    """The localisers' input from a validated observation (arrays as the pipeline builds
    them)."""

    def arr(v: object, shape: tuple[int, ...] | None = None) -> np.ndarray | None:
        return None if v is None else np.asarray(v, dtype=np.float64).reshape(shape or (-1,))

    return Observation(
        c_fix=arr(o.c_fix),
        c_eih=arr(o.c_eih),
        T_base_fix=arr(o.T_base_fix, (4, 4)),
        T_base_eih=arr(o.T_base_eih, (4, 4)),
        ray_fix=arr(o.ray_fix),
        ray_eih=arr(o.ray_eih),
        cloud_fix=arr(o.cloud_fix, (-1, 3)),
        cloud_eih=arr(o.cloud_eih, (-1, 3)),
        radius=o.radius,
    )


def _small(err: dict) -> dict:
    """A validation error as the 422 handler will echo it (``input`` cut already), so that a
    bad 1000-item batch does not come back from the worker whole."""
    err = dict(err)
    if "input" in err:
        err["input"] = json_safe(err["input"])
    if "ctx" in err:
        err["ctx"] = jsonable_encoder(err["ctx"])
    return err
