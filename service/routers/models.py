from __future__ import annotations

import json

from fastapi import APIRouter, Depends

from models.checkpoint import CHECKPOINT_DIR

from ..core import Services
from ..deps import get_services
from ..schemas.common import ModelInfo

router = APIRouter(prefix="/v1", tags=["models"])


@router.get("/models", response_model=list[ModelInfo])
async def list_models(services: Services = Depends(get_services)) -> list[ModelInfo]:
    out = []
    for name, dom in services.domains.items():
        manifest = json.loads((CHECKPOINT_DIR / f"{name}_diffusion.json").read_text())
        out.append(ModelInfo(name=f"{name}_diffusion", domain=name, kind="diffusion", version=manifest["sha256"][:12],
                             sha256=manifest["sha256"], parameters=manifest["parameters"], trained=True,
                             summary={"metrics": manifest.get("metrics"), "command": manifest.get("command"),
                                      "training_seconds": manifest.get("training_seconds"),
                                      "inference_steps": manifest.get("inference_steps"),
                                      "data": {k: manifest.get("data", {}).get(k) for k in ("file", "train", "val")}}))
        for view, policy in dom.policies.items():
            pm: dict = getattr(policy, "manifest", {})
            actor = getattr(policy, "actor", None)  # the served network only, not the critics kept for resuming
            out.append(ModelInfo(name=f"{name}_policy_{view}", domain=name, kind="policy",
                                 version=pm.get("sha256", "scripted")[:12], sha256=pm.get("sha256", ""),
                                 parameters=sum(p.numel() for p in actor.parameters()) if actor else 0,
                                 trained=policy.trained,
                                 summary={"policy": policy.name, "metrics": pm.get("metrics"),
                                          "command": pm.get("command"),
                                          "training_seconds": pm.get("training_seconds")}))
        cm = dom.costmap_manifest
        if cm is not None:
            out.append(ModelInfo(name=f"{name}_costmap", domain=name, kind="costmap", version=cm["sha256"][:12],
                                 sha256=cm["sha256"], parameters=int(cm["parameters"]), trained=True,
                                 summary={"metrics": cm.get("metrics"), "command": cm.get("command")}))
        else:  # the obstacle-only grid: nothing learned, and labelled so
            out.append(ModelInfo(name=f"{name}_costmap", domain=name, kind="costmap", version="stand-in",
                                 sha256="", parameters=0, trained=False,
                                 summary={"costmap": "obstacle-only stand-in (no learned costmap is served)"}))
    return out
