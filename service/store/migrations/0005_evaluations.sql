-- Evaluations (service.evaluations): rollouts of a stored plan, run by one worker (owner) that updates the row as
-- episodes finish; another worker takes over a row whose updated_at has gone stale. Purged with the plans.
CREATE TABLE evaluations (
    id TEXT COLLATE "C" PRIMARY KEY,
    plan_id TEXT COLLATE "C" NOT NULL,
    status TEXT NOT NULL,
    owner TEXT NOT NULL,
    body TEXT NOT NULL,
    created_at TEXT COLLATE "C" NOT NULL,
    updated_at TEXT COLLATE "C" NOT NULL
);
CREATE INDEX evaluations_updated ON evaluations (updated_at);
