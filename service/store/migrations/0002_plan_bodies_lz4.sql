-- Plan bodies (about 3 kB of JSON each, over the 2 kB at which PostgreSQL compresses a value) compress with lz4
-- rather than the default pglz, which takes longer for a few percent less space (16 plans a commit by COPY: 4.6 ms
-- with pglz, 2.7 ms with lz4; `python benchmarks/store_writes.py`). A server built without lz4 keeps pglz; the
-- bodies read back the same either way.
DO $$
BEGIN
    ALTER TABLE plans ALTER COLUMN body SET COMPRESSION lz4;
EXCEPTION WHEN feature_not_supported THEN
    RAISE NOTICE 'this server has no lz4: plan bodies stay compressed with pglz';
END
$$;
