-- stickslip schema, PostgreSQL flavour. Times are milliseconds since the Unix epoch.
CREATE TABLE labs (
    id            TEXT PRIMARY KEY,
    name          TEXT NOT NULL UNIQUE,
    created_at_ms BIGINT NOT NULL
);

CREATE TABLE tokens (
    token_hash    TEXT PRIMARY KEY,           -- hex SHA-256 of the bearer token
    lab_id        TEXT NOT NULL REFERENCES labs(id),
    created_at_ms BIGINT NOT NULL
);

CREATE TABLE rigs (
    id            TEXT PRIMARY KEY,
    lab_id        TEXT NOT NULL REFERENCES labs(id),
    name          TEXT NOT NULL,
    defaults      TEXT NOT NULL,              -- JSON: mass_kg, controller, quantization
    created_at_ms BIGINT NOT NULL
);
CREATE INDEX rigs_by_lab ON rigs(lab_id, created_at_ms);

-- Every upload, stored verbatim before anything is derived from it.
CREATE TABLE datasets (
    id              TEXT PRIMARY KEY,
    lab_id          TEXT NOT NULL REFERENCES labs(id),
    rig_id          TEXT NOT NULL REFERENCES rigs(id),
    kind            TEXT NOT NULL CHECK (kind IN ('sticking_limits', 'trace')),
    content_type    TEXT NOT NULL,
    raw_body        BYTEA NOT NULL,
    metadata_raw    TEXT,                     -- the Experiment-Metadata header as sent
    experiment      TEXT,                     -- the resolved experiment JSON (traces)
    derived         TEXT,                     -- estimate / analysis JSON, once computed
    error           TEXT,                     -- JSON problem when the upload was rejected
    created_at_ms   BIGINT NOT NULL
);
CREATE INDEX datasets_by_rig ON datasets(rig_id, created_at_ms);

CREATE TABLE fits (
    id                  TEXT PRIMARY KEY,
    lab_id              TEXT NOT NULL REFERENCES labs(id),
    rig_id              TEXT NOT NULL REFERENCES rigs(id),
    trace_id            TEXT NOT NULL REFERENCES datasets(id),
    sticking_limits_id  TEXT REFERENCES datasets(id),
    family              TEXT NOT NULL,
    seed                BIGINT NOT NULL,     -- u64 stored bit-for-bit as i64
    max_evaluations     BIGINT NOT NULL,
    time_budget_ms      BIGINT NOT NULL,
    status              TEXT NOT NULL CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    cancel_requested    BOOLEAN NOT NULL DEFAULT FALSE,
    iterations          BIGINT NOT NULL DEFAULT 0,
    evaluations         BIGINT NOT NULL DEFAULT 0,
    best_cost           DOUBLE PRECISION,
    phase               TEXT,
    attempts            BIGINT NOT NULL DEFAULT 0,
    lease_owner         TEXT,
    lease_expires_at_ms BIGINT,
    created_at_ms       BIGINT NOT NULL,
    started_at_ms       BIGINT,
    finished_at_ms      BIGINT,
    failure             TEXT,
    model_id            TEXT
);
CREATE INDEX fits_queue ON fits(status, created_at_ms);

CREATE TABLE models (
    id            TEXT PRIMARY KEY,
    lab_id        TEXT NOT NULL REFERENCES labs(id),
    rig_id        TEXT NOT NULL REFERENCES rigs(id),
    fit_id        TEXT NOT NULL UNIQUE REFERENCES fits(id),
    family        TEXT NOT NULL,
    body          TEXT NOT NULL,              -- the whole fit result JSON
    created_at_ms BIGINT NOT NULL
);
CREATE INDEX models_by_rig ON models(rig_id, created_at_ms);

CREATE TABLE idempotency_keys (
    lab_id        TEXT NOT NULL REFERENCES labs(id),
    route         TEXT NOT NULL,
    key           TEXT NOT NULL,
    request_hash  TEXT NOT NULL,
    status_code   BIGINT,                    -- NULL while the first request is in flight
    response_body TEXT,
    location      TEXT,
    created_at_ms BIGINT NOT NULL,
    PRIMARY KEY (lab_id, route, key)
);
