"""Rollouts of a stored plan: ``POST /v1/plans/{id}/evaluations`` and ``/v1/evaluations/{id}``."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Path, Query, Response
from fastapi.responses import JSONResponse
from starlette.concurrency import run_in_threadpool

from ..core import Services
from ..deps import get_services, require_write
from ..schemas.evaluation import Evaluation, EvaluationRequest, EvaluationTrail
from ..schemas.types import HEX_ID_PATTERN
from ..validation import JsonRoute
from .statuses import WRITE, errors

router = APIRouter(prefix="/v1", tags=["evaluations"], route_class=JsonRoute)
EVALUATION_ID = Path(pattern=HEX_ID_PATTERN, description="32 hex characters")


@router.post("/plans/{plan_id}/evaluations", response_model=Evaluation, dependencies=[Depends(require_write)],
             responses={**errors(*WRITE, 404, 413, 422, 429, 503), 202: {"model": Evaluation, "description": "still "
                        "running after wait_s: poll the Location"}}, status_code=200)
async def evaluate_plan(body: EvaluationRequest, response: Response,
                        plan_id: str = Path(pattern=HEX_ID_PATTERN, description="32 hex characters"),
                        services: Services = Depends(get_services)) -> Evaluation | JSONResponse:
    """Play the plan's best path in simulated episodes with the served low level and the pursuit team: success
    rate, detections (mean, interval, distribution), time to the hideout, the first detection, and every episode
    (replay one at `.../episodes/{index}`). The same plan, seeds and settings give the same evaluation: asked
    again, it is answered from the store (or waited on while it runs)."""
    ev = services.evaluations
    rec = await ev.wait(await run_in_threadpool(ev.start, plan_id, body), body.wait_s)
    made = ev.describe(rec)
    location = f"/v1/evaluations/{rec.evaluation_id}"
    if rec.status == "running":
        return JSONResponse(made.model_dump(mode="json"), status_code=202, headers={"Location": location})
    response.headers["Location"] = location
    return made


@router.get("/evaluations/{evaluation_id}", response_model=Evaluation, responses=errors(404, 422, 503))
async def get_evaluation(evaluation_id: str = EVALUATION_ID,
                         wait_s: float = Query(0.0, ge=0, le=60, description="wait this long for it to finish"),
                         services: Services = Depends(get_services)) -> Evaluation:
    """An evaluation: its progress while running (`episodes_done`), its summary and episodes once done."""
    ev = services.evaluations
    rec = await run_in_threadpool(ev.get, evaluation_id)
    return ev.describe(await ev.wait(rec, wait_s))


@router.delete("/evaluations/{evaluation_id}", status_code=204, dependencies=[Depends(require_write)],
               responses=errors(*WRITE, 404, 422, 503))
async def delete_evaluation(evaluation_id: str = EVALUATION_ID,
                            services: Services = Depends(get_services)) -> Response:
    """Cancel a running evaluation, or forget a finished one."""
    await run_in_threadpool(services.evaluations.delete, evaluation_id)
    return Response(status_code=204)


@router.get("/evaluations/{evaluation_id}/episodes/{index}", response_model=EvaluationTrail,
            responses=errors(404, 422, 503))
async def evaluation_trail(evaluation_id: str = EVALUATION_ID,
                           index: int = Path(ge=0, description="the episode's place in the evaluation (0-based)"),
                           services: Services = Depends(get_services)) -> EvaluationTrail:
    """One episode of the evaluation replayed from its seed: the evader's and every pursuer's position at every
    step, and each detection with the pursuers that made it."""
    return await services.read(services.evaluations.trail, evaluation_id, index)
