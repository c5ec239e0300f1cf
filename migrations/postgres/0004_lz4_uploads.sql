-- Uploads and their results are compressed with lz4 instead of pglz: a
-- 1920-row trace (49 kB) and its analysis are TOASTed on every upload, and
-- pglz's compression was most of PostgreSQL's time per upload (scripts/load:
-- about 550 traces/s with pglz, about 740 with lz4, 64 clients, 2 cores).
-- Only new values are affected. A server built without lz4 keeps pglz.
DO $$
BEGIN
    ALTER TABLE datasets ALTER COLUMN raw_body SET COMPRESSION lz4;
    ALTER TABLE datasets ALTER COLUMN experiment SET COMPRESSION lz4;
    ALTER TABLE dataset_results ALTER COLUMN derived SET COMPRESSION lz4;
    ALTER TABLE dataset_results ALTER COLUMN error SET COMPRESSION lz4;
EXCEPTION WHEN OTHERS THEN
    RAISE NOTICE 'lz4 compression is not available (%); uploads keep pglz', SQLERRM;
END
$$;
