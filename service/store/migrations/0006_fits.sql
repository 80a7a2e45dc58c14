-- Fits (service.fit_jobs): a fit of an uploaded world, run by one worker (owner) that updates the row as the fit
-- goes; another worker takes over a row whose updated_at has gone stale. Never purged: a fit is rare and its row
-- is what a user reads back.
CREATE TABLE fits (
    id TEXT COLLATE "C" PRIMARY KEY,
    world TEXT COLLATE "C" NOT NULL,
    status TEXT NOT NULL,
    owner TEXT NOT NULL,
    body TEXT NOT NULL,
    created_at TEXT COLLATE "C" NOT NULL,
    updated_at TEXT COLLATE "C" NOT NULL
);
CREATE INDEX fits_listed ON fits (created_at, id);
-- Archives (service.archives): uploaded worlds with their rasters and fitted bundles, as tar files, one immutable
-- row per (kind, name, version); the newest version of a bundle is the one every replica serves.
CREATE TABLE archives (
    kind TEXT COLLATE "C" NOT NULL,
    name TEXT COLLATE "C" NOT NULL,
    version TEXT COLLATE "C" NOT NULL,
    archive BYTEA NOT NULL,
    info TEXT NOT NULL,
    created_at TEXT COLLATE "C" NOT NULL,
    PRIMARY KEY (kind, name, version)
);
