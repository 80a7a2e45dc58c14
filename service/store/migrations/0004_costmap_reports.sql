-- Reports (service.reports): played episodes reported against a hazard costmap, each as the per-pixel counts it
-- adds. Written in the costmap's own transaction with the grid they change; deleted with the costmap.
CREATE TABLE costmap_reports (
    costmap_id TEXT COLLATE "C" NOT NULL,
    report_id TEXT COLLATE "C" NOT NULL,
    body TEXT NOT NULL,
    created_at TEXT COLLATE "C" NOT NULL,
    PRIMARY KEY (costmap_id, report_id)
);
