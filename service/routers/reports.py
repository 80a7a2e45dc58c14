"""``/v1/costmaps/{id}/reports``: played episodes reported against a hazard costmap (``service.reports``)."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Header, Response
from starlette.concurrency import run_in_threadpool

from ..core import Services
from ..deps import get_services, require_write
from ..schemas.costmap import CostmapInfo
from ..schemas.report import ReportList, ReportsAnswer, ReportsIn
from ..validation import JsonRoute, costmap_id_path, report_id_path
from .statuses import WRITE, errors

router = APIRouter(prefix="/v1/costmaps", tags=["reports"], route_class=JsonRoute)
CHANGE = errors(*WRITE, 404, 412, 413, 422, 503, why={409: "`not_a_hazard`: the costmap is not a hazard estimated "
                                                      "from counts; `too_many_reports`: DRP_MAX_REPORTS held"})
IF_MATCH = Header(None, description="the costmap's ETag: 412 if it changed since (leave it out to apply the "
                  "reports to whatever version is current)")


@router.post("/{costmap_id}/reports", response_model=ReportsAnswer, dependencies=[Depends(require_write)],
             responses=CHANGE)
async def add_reports(body: ReportsIn, response: Response, costmap_id: str = Depends(costmap_id_path),
                      if_match: str | None = IF_MATCH,
                      services: Services = Depends(get_services)) -> ReportsAnswer:
    """Report played episodes (trails with a detected flag per step, or served episodes' ids): their steps are
    counted into the hazard, which is estimated again (a new version and ETag). A report id counted before is
    not counted again (`already`), so a retry is safe."""
    answer = await services.reports.add(costmap_id, body, if_match)
    response.headers["ETag"] = answer.costmap.etag
    return answer


@router.get("/{costmap_id}/reports", response_model=ReportList, responses=errors(404, 422, 503))
def list_reports(costmap_id: str = Depends(costmap_id_path),
                 services: Services = Depends(get_services)) -> ReportList:
    """Every report the costmap holds, oldest first, with the steps they added."""
    return services.reports.list(costmap_id)


@router.delete("/{costmap_id}/reports/{report_id}", response_model=CostmapInfo,
               dependencies=[Depends(require_write)], responses=CHANGE)
async def delete_report(response: Response, costmap_id: str = Depends(costmap_id_path),
                        report_id: str = Depends(report_id_path), if_match: str | None = IF_MATCH,
                        services: Services = Depends(get_services)) -> CostmapInfo:
    """Remove a report: exactly the counts it added are taken away and the hazard is estimated again."""
    cm = await run_in_threadpool(services.reports.delete, costmap_id, report_id, if_match)
    response.headers["ETag"] = cm.etag
    return services.costmaps.info(cm)
