-- What is derived from an upload lives in its own small row, so that recording
-- it never rewrites the datasets row with its raw body (SQLite rewrites a whole
-- row on UPDATE, and PostgreSQL writes a new tuple version). The raw row is
-- written once, before this one. The old datasets.derived / datasets.error
-- columns are kept (never written again) and their values moved here.
CREATE TABLE dataset_results (
    dataset_id    TEXT PRIMARY KEY REFERENCES datasets(id),
    derived       TEXT,                     -- estimate / analysis JSON
    error         TEXT                      -- JSON problem when the upload was rejected
);

INSERT INTO dataset_results (dataset_id, derived, error)
    SELECT id, derived, error FROM datasets WHERE derived IS NOT NULL OR error IS NOT NULL;
