-- The PostgreSQL store's tables: the SQLite store's. An episode's state that a step changes (steps,
-- waypoint_index, finished, path_version) is in columns; the body holds the rest (what a switch of plan changes).
-- Ids and times sort bytewise (COLLATE "C"), as in SQLite: pages are keyset ranges over (created_at, id), and a
-- language's collation would order them differently from one database to the next (and more slowly).
CREATE TABLE costmaps (
    id TEXT COLLATE "C" PRIMARY KEY,
    domain TEXT NOT NULL,
    version BIGINT NOT NULL,
    source TEXT NOT NULL,
    resolution DOUBLE PRECISION NOT NULL,
    "rows" INTEGER NOT NULL,
    cols INTEGER NOT NULL,
    grid BYTEA NOT NULL,
    zones TEXT NOT NULL,
    updated_at TEXT COLLATE "C" NOT NULL
);

CREATE TABLE plans (
    id TEXT COLLATE "C" PRIMARY KEY,
    domain TEXT NOT NULL,
    body TEXT NOT NULL,
    created_at TEXT COLLATE "C" NOT NULL
);
CREATE INDEX plans_listed ON plans (created_at, id);
CREATE INDEX plans_listed_by_domain ON plans (domain, created_at, id);

CREATE TABLE episodes (
    id TEXT COLLATE "C" PRIMARY KEY,
    domain TEXT NOT NULL,
    steps INTEGER NOT NULL,
    waypoint_index INTEGER NOT NULL,
    finished BOOLEAN NOT NULL,
    path_version INTEGER NOT NULL,
    body TEXT NOT NULL,
    updated_at TEXT COLLATE "C" NOT NULL,
    created_at TEXT COLLATE "C" NOT NULL
);
CREATE INDEX episodes_updated ON episodes (updated_at);
CREATE INDEX episodes_listed ON episodes (created_at, id);

-- Where the evader was at each step: "x,y;" entries, a row per 32 steps (chunk = step // 32), gone with the
-- episode.
CREATE TABLE episode_trails (
    episode_id TEXT COLLATE "C" NOT NULL REFERENCES episodes (id) ON DELETE CASCADE,
    chunk INTEGER NOT NULL,
    positions TEXT NOT NULL,
    PRIMARY KEY (episode_id, chunk)
);

CREATE TABLE meta (
    key TEXT COLLATE "C" PRIMARY KEY,
    value TEXT NOT NULL
);
