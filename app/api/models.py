"""``GET /models`` (the learners and their trained models) and ``POST /models/train``."""

from __future__ import annotations

import json

from fastapi import APIRouter, HTTPException

from localisation.evaluation import PAPER_MED_MM
from localisation.learners import LEARNERS

from ..training import DatasetNotFound
from .auth import OPERATOR_ERRORS, VIEWER_ERRORS, Operator, Viewer
from .deps import RuntimeDep
from .schemas import Learner, Models, TrainIn, TrainingTask, problem

router = APIRouter(prefix="/models", tags=["models"], responses=VIEWER_ERRORS)


def learner(runtime, method: str) -> Learner:
    folder = runtime.methods.model_folder(method)
    try:
        meta = json.loads((folder / "meta.json").read_text())
    except FileNotFoundError:
        return Learner(
            method=method,
            trained=False,
            path=None,
            saved=None,
            dataset=None,
            n_samples=None,
            paper_med_mm=PAPER_MED_MM.get(method),
        )
    held_out = meta.get("evaluation") or {}
    return Learner(
        method=method,
        trained=True,
        path=str(folder),
        saved=meta.get("saved"),
        dataset=meta.get("dataset"),
        n_samples=(meta.get("training") or {}).get("n_samples"),
        med_mm=held_out.get("med_mm"),
        med_mm_sd=held_out.get("med_mm_sd"),
        splits=held_out.get("splits"),
        paper_med_mm=PAPER_MED_MM.get(method),
    )


@router.get("", response_model=Models, dependencies=[Viewer])
def models(runtime: RuntimeDep) -> Models:
    """Every learner, whether it has a trained model, and this session's training tasks."""
    tasks = sorted(runtime.trainer.tasks.values(), key=lambda t: t.id) if runtime.trainer else []
    return Models(
        learners=[learner(runtime, m) for m in LEARNERS],
        tasks=[TrainingTask.model_validate(t) for t in tasks],
    )


@router.post(
    "/train",
    status_code=202,
    response_model=TrainingTask,
    dependencies=[Operator],
    responses={**OPERATOR_ERRORS, 400: problem("not a learner"), 404: problem("no such data set")},
)
def train(body: TrainIn, runtime: RuntimeDep) -> TrainingTask:
    """Train ``method`` on data set ``dataset`` in the background; follow it in ``GET /models``
    or the ``model.*`` WebSocket events."""
    try:
        task = runtime.trainer.submit(body.method.value, body.dataset, body.seed)
    except DatasetNotFound as e:
        raise HTTPException(404, str(e)) from e
    except ValueError as e:
        raise HTTPException(400, str(e)) from e
    return TrainingTask.model_validate(task)
