-- Plan bodies (about 3 kB of JSON each, over the 2 kB at which PostgreSQL compresses a value) compress with lz4
-- rather than the default pglz, which costs the server several times the CPU for a few percent less space (the
-- store's cost per plan: `python benchmarks/scale_out.py --only costs`). A server built without lz4 keeps pglz;
-- the bodies read back the same either way.
DO $$
BEGIN
    ALTER TABLE plans ALTER COLUMN body SET COMPRESSION lz4;
EXCEPTION WHEN feature_not_supported THEN
    RAISE NOTICE 'this server has no lz4: plan bodies stay compressed with pglz';
END
$$;
