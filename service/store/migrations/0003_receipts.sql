-- Receipts (service.idempotency): the answer to a write that asked to happen once, stored in the write's own
-- transaction, kept DRP_IDEMPOTENCY_TTL_S (a day by default). A write whose (scope, key) is taken does not happen.
CREATE TABLE receipts (
    scope TEXT COLLATE "C" NOT NULL,
    key TEXT COLLATE "C" NOT NULL,
    fingerprint TEXT NOT NULL,
    status INTEGER NOT NULL,
    body BYTEA NOT NULL,
    headers TEXT NOT NULL,
    created_at TEXT COLLATE "C" NOT NULL,
    PRIMARY KEY (scope, key)
);
CREATE INDEX receipts_created ON receipts (created_at);
