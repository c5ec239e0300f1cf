//! The SQL both backends share, written once. `$N` placeholders work on
//! SQLite and PostgreSQL alike; `impl_store!` expands the same method bodies
//! for each backend's pool type. The only per-backend pieces are the claim
//! statement and the statement that stores an upload with its result.

/// The insert of a `NewDataset`, its nine columns as `$1`..`$9` in the
/// order [`bind_new_dataset!`] binds them: the plain insert and both
/// backends' upload-with-result statements are built on it.
macro_rules! insert_dataset_sql {
    () => {
        "INSERT INTO datasets (id, lab_id, rig_id, kind, content_type, raw_body, metadata_raw, experiment, created_at_ms) \
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9)"
    };
}

pub(crate) use insert_dataset_sql;

/// Binds a `NewDataset`'s nine columns to `$1`..`$9`, in table order.
macro_rules! bind_new_dataset {
    ($q:expr, $d:expr) => {
        $q.bind(&$d.id)
            .bind(&$d.lab_id)
            .bind(&$d.rig_id)
            .bind($d.kind.as_str())
            .bind(&$d.content_type)
            .bind(&$d.raw_body)
            .bind(&$d.metadata_raw)
            .bind(&$d.experiment)
            .bind($d.created_at_ms)
    };
}

pub(crate) use bind_new_dataset;

macro_rules! impl_store {
    ($store:ty, $db:ty, $backend:literal, $claim_sql:expr, $upload_with_result_sql:expr) => {
        #[async_trait::async_trait]
        impl $crate::store::Store for $store {
            fn backend(&self) -> &'static str {
                $backend
            }

            async fn ready(&self) -> $crate::store::StoreResult<bool> {
                let applied: Vec<(i64,)> =
                    sqlx::query_as("SELECT version FROM _sqlx_migrations WHERE success = TRUE")
                        .fetch_all(&self.read)
                        .await?;
                let applied: std::collections::HashSet<i64> = applied.into_iter().map(|r| r.0).collect();
                Ok(Self::migrator().iter().all(|m| applied.contains(&m.version)))
            }

            async fn ensure_lab(&self, name: &str) -> $crate::store::StoreResult<$crate::store::Lab> {
                sqlx::query("INSERT INTO labs (id, name, created_at_ms) VALUES ($1, $2, $3) ON CONFLICT (name) DO NOTHING")
                    .bind($crate::store::new_id())
                    .bind(name)
                    .bind($crate::store::now_ms())
                    .execute(&self.write)
                    .await?;
                sqlx::query_as("SELECT id, name, created_at_ms FROM labs WHERE name = $1")
                    .bind(name)
                    .fetch_one(&self.write)
                    .await
            }

            async fn insert_token(&self, lab_id: &str, token_hash: &str) -> $crate::store::StoreResult<()> {
                sqlx::query("INSERT INTO tokens (token_hash, lab_id, created_at_ms) VALUES ($1, $2, $3)")
                    .bind(token_hash)
                    .bind(lab_id)
                    .bind($crate::store::now_ms())
                    .execute(&self.write)
                    .await?;
                Ok(())
            }

            async fn lab_for_token(&self, token_hash: &str) -> $crate::store::StoreResult<Option<String>> {
                let row: Option<(String,)> = sqlx::query_as("SELECT lab_id FROM tokens WHERE token_hash = $1")
                    .bind(token_hash)
                    .fetch_optional(&self.read)
                    .await?;
                Ok(row.map(|r| r.0))
            }

            async fn delete_token(&self, token_hash: &str) -> $crate::store::StoreResult<bool> {
                let n = sqlx::query("DELETE FROM tokens WHERE token_hash = $1")
                    .bind(token_hash)
                    .execute(&self.write)
                    .await?
                    .rows_affected();
                Ok(n == 1)
            }

            async fn insert_rig(&self, rig: &$crate::store::Rig) -> $crate::store::StoreResult<()> {
                sqlx::query("INSERT INTO rigs (id, lab_id, name, defaults, created_at_ms) VALUES ($1, $2, $3, $4, $5)")
                    .bind(&rig.id)
                    .bind(&rig.lab_id)
                    .bind(&rig.name)
                    .bind(&rig.defaults)
                    .bind(rig.created_at_ms)
                    .execute(&self.write)
                    .await?;
                Ok(())
            }

            async fn get_rig(&self, lab_id: &str, id: &str) -> $crate::store::StoreResult<Option<$crate::store::Rig>> {
                sqlx::query_as("SELECT id, lab_id, name, defaults, created_at_ms FROM rigs WHERE id = $1 AND lab_id = $2")
                    .bind(id)
                    .bind(lab_id)
                    .fetch_optional(&self.read)
                    .await
            }

            async fn list_rigs(&self, lab_id: &str) -> $crate::store::StoreResult<Vec<$crate::store::Rig>> {
                sqlx::query_as(
                    "SELECT id, lab_id, name, defaults, created_at_ms FROM rigs WHERE lab_id = $1 ORDER BY created_at_ms, id",
                )
                .bind(lab_id)
                .fetch_all(&self.read)
                .await
            }

            async fn insert_dataset(&self, d: &$crate::store::NewDataset) -> $crate::store::StoreResult<()> {
                let q = sqlx::query($crate::store::sql::insert_dataset_sql!());
                $crate::store::sql::bind_new_dataset!(q, d)
                    .execute(&self.write)
                    .await?;
                Ok(())
            }

            async fn set_dataset_result(
                &self,
                id: &str,
                derived: Option<&str>,
                error: Option<&str>,
            ) -> $crate::store::StoreResult<()> {
                // Its own row (see migration 0002): the raw row is never rewritten.
                sqlx::query(
                    "INSERT INTO dataset_results (dataset_id, derived, error) VALUES ($1, $2, $3) \
                     ON CONFLICT (dataset_id) DO UPDATE SET derived = excluded.derived, error = excluded.error",
                )
                    .bind(id)
                    .bind(derived)
                    .bind(error)
                    .execute(&self.write)
                    .await?;
                Ok(())
            }

            async fn insert_dataset_with_result(
                &self,
                d: &$crate::store::NewDataset,
                derived: Option<&str>,
                error: Option<&str>,
            ) -> $crate::store::StoreResult<()> {
                $crate::store::sql::bind_new_dataset!(sqlx::query($upload_with_result_sql), d)
                    .bind(derived)
                    .bind(error)
                    .execute(&self.write)
                    .await?;
                Ok(())
            }

            async fn get_dataset(&self, lab_id: &str, id: &str) -> $crate::store::StoreResult<Option<$crate::store::Dataset>> {
                sqlx::query_as(
                    "SELECT d.id, d.lab_id, d.rig_id, d.kind, d.content_type, d.raw_body, d.metadata_raw, d.experiment, \
                     r.derived, r.error, d.created_at_ms \
                     FROM datasets d LEFT JOIN dataset_results r ON r.dataset_id = d.id WHERE d.id = $1 AND d.lab_id = $2",
                )
                .bind(id)
                .bind(lab_id)
                .fetch_optional(&self.read)
                .await
            }

            async fn datasets_without_result(
                &self,
                before_ms: i64,
                limit: i64,
            ) -> $crate::store::StoreResult<Vec<(String, String)>> {
                sqlx::query_as(
                    "SELECT d.lab_id, d.id FROM datasets d \
                     WHERE NOT EXISTS (SELECT 1 FROM dataset_results r WHERE r.dataset_id = d.id) \
                     AND d.created_at_ms < $1 ORDER BY d.created_at_ms, d.id LIMIT $2",
                )
                .bind(before_ms)
                .bind(limit)
                .fetch_all(&self.read)
                .await
            }

            async fn list_datasets(
                &self,
                lab_id: &str,
                rig_id: &str,
                kind: &str,
                after: &$crate::store::Cursor,
                limit: i64,
            ) -> $crate::store::StoreResult<Vec<$crate::store::UploadRow>> {
                sqlx::query_as(
                    "SELECT d.id, d.rig_id, d.kind, d.created_at_ms, \
                     (r.derived IS NOT NULL) AS accepted, (r.error IS NOT NULL) AS rejected \
                     FROM datasets d LEFT JOIN dataset_results r ON r.dataset_id = d.id \
                     WHERE d.lab_id = $1 AND d.rig_id = $2 AND d.kind = $3 \
                     AND (d.created_at_ms < $4 OR (d.created_at_ms = $4 AND d.id < $5)) \
                     ORDER BY d.created_at_ms DESC, d.id DESC LIMIT $6",
                )
                .bind(lab_id)
                .bind(rig_id)
                .bind(kind)
                .bind(after.created_at_ms)
                .bind(&after.id)
                .bind(limit)
                .fetch_all(&self.read)
                .await
            }

            async fn list_fits(
                &self,
                lab_id: &str,
                after: &$crate::store::Cursor,
                limit: i64,
            ) -> $crate::store::StoreResult<Vec<$crate::store::Fit>> {
                sqlx::query_as(
                    "SELECT * FROM fits WHERE lab_id = $1 \
                     AND (created_at_ms < $2 OR (created_at_ms = $2 AND id < $3)) \
                     ORDER BY created_at_ms DESC, id DESC LIMIT $4",
                )
                .bind(lab_id)
                .bind(after.created_at_ms)
                .bind(&after.id)
                .bind(limit)
                .fetch_all(&self.read)
                .await
            }

            async fn list_datasets_for_rig(&self, lab_id: &str, rig_id: &str) -> $crate::store::StoreResult<Vec<$crate::store::DatasetSummary>> {
                sqlx::query_as(
                    "SELECT d.id, d.kind, d.created_at_ms, CAST(LENGTH(d.raw_body) AS BIGINT) AS bytes, r.error \
                     FROM datasets d LEFT JOIN dataset_results r ON r.dataset_id = d.id \
                     WHERE d.rig_id = $1 AND d.lab_id = $2 ORDER BY d.created_at_ms, d.id",
                )
                .bind(rig_id)
                .bind(lab_id)
                .fetch_all(&self.read)
                .await
            }

            async fn insert_fit(&self, f: &$crate::store::NewFit) -> $crate::store::StoreResult<()> {
                sqlx::query(
                    "INSERT INTO fits (id, lab_id, rig_id, trace_id, sticking_limits_id, family, seed, max_evaluations, \
                     time_budget_ms, status, created_at_ms, request_warnings) \
                     VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, 'queued', $10, $11)",
                )
                .bind(&f.id)
                .bind(&f.lab_id)
                .bind(&f.rig_id)
                .bind(&f.trace_id)
                .bind(&f.sticking_limits_id)
                .bind(&f.family)
                .bind(f.seed as i64)
                .bind(f.max_evaluations)
                .bind(f.time_budget_ms)
                .bind(f.created_at_ms)
                .bind(&f.request_warnings)
                .execute(&self.write)
                .await?;
                Ok(())
            }

            async fn get_fit(&self, lab_id: &str, id: &str) -> $crate::store::StoreResult<Option<$crate::store::Fit>> {
                sqlx::query_as("SELECT * FROM fits WHERE id = $1 AND lab_id = $2")
                    .bind(id)
                    .bind(lab_id)
                    .fetch_optional(&self.read)
                    .await
            }

            async fn claim_fit(&self, owner: &str, now_ms: i64, lease_ms: i64) -> $crate::store::StoreResult<Option<$crate::store::Fit>> {
                sqlx::query_as($claim_sql)
                    .bind(owner)
                    .bind(now_ms)
                    .bind(now_ms + lease_ms)
                    .fetch_optional(&self.write)
                    .await
            }

            async fn heartbeat(
                &self,
                id: &str,
                owner: &str,
                p: &$crate::store::Progress,
                lease_until_ms: i64,
            ) -> $crate::store::StoreResult<$crate::store::Heartbeat> {
                let row: Option<(bool,)> = sqlx::query_as(
                    "UPDATE fits SET lease_expires_at_ms = $3, iterations = $4, evaluations = $5, best_cost = $6, phase = $7 \
                     WHERE id = $1 AND lease_owner = $2 AND status = 'running' RETURNING cancel_requested",
                )
                .bind(id)
                .bind(owner)
                .bind(lease_until_ms)
                .bind(p.iterations)
                .bind(p.evaluations)
                .bind(p.best_cost)
                .bind(&p.phase)
                .fetch_optional(&self.write)
                .await?;
                Ok(match row {
                    Some((cancel_requested,)) => $crate::store::Heartbeat { lease_held: true, cancel_requested },
                    None => $crate::store::Heartbeat { lease_held: false, cancel_requested: false },
                })
            }

            async fn complete_fit(
                &self,
                id: &str,
                owner: &str,
                p: &$crate::store::Progress,
                m: &$crate::store::NewModel,
            ) -> $crate::store::StoreResult<bool> {
                let mut tx = self.write.begin().await?;
                let done = sqlx::query(
                    "UPDATE fits SET status = 'succeeded', finished_at_ms = $3, model_id = $4, iterations = $5, \
                     evaluations = $6, best_cost = $7, phase = $8, lease_owner = NULL, lease_expires_at_ms = NULL \
                     WHERE id = $1 AND lease_owner = $2 AND status = 'running'",
                )
                .bind(id)
                .bind(owner)
                .bind(m.created_at_ms)
                .bind(&m.id)
                .bind(p.iterations)
                .bind(p.evaluations)
                .bind(p.best_cost)
                .bind(&p.phase)
                .execute(&mut *tx)
                .await?
                .rows_affected();
                if done != 1 {
                    tx.rollback().await?;
                    return Ok(false);
                }
                sqlx::query(
                    "INSERT INTO models (id, lab_id, rig_id, fit_id, family, body, created_at_ms) VALUES ($1, $2, $3, $4, $5, $6, $7)",
                )
                .bind(&m.id)
                .bind(&m.lab_id)
                .bind(&m.rig_id)
                .bind(&m.fit_id)
                .bind(&m.family)
                .bind(&m.body)
                .bind(m.created_at_ms)
                .execute(&mut *tx)
                .await?;
                tx.commit().await?;
                Ok(true)
            }

            async fn finish_fit(
                &self,
                id: &str,
                owner: &str,
                status: $crate::store::FitStatus,
                p: &$crate::store::Progress,
                failure: Option<&str>,
            ) -> $crate::store::StoreResult<bool> {
                let n = sqlx::query(
                    "UPDATE fits SET status = $3, finished_at_ms = $4, failure = $5, iterations = $6, evaluations = $7, \
                     best_cost = $8, phase = $9, lease_owner = NULL, lease_expires_at_ms = NULL \
                     WHERE id = $1 AND lease_owner = $2 AND status = 'running'",
                )
                .bind(id)
                .bind(owner)
                .bind(status.as_str())
                .bind($crate::store::now_ms())
                .bind(failure)
                .bind(p.iterations)
                .bind(p.evaluations)
                .bind(p.best_cost)
                .bind(&p.phase)
                .execute(&self.write)
                .await?
                .rows_affected();
                Ok(n == 1)
            }

            async fn release_fit(&self, id: &str, owner: &str) -> $crate::store::StoreResult<bool> {
                let n = sqlx::query(
                    "UPDATE fits SET status = 'queued', lease_owner = NULL, lease_expires_at_ms = NULL, started_at_ms = NULL, \
                     attempts = attempts - 1 WHERE id = $1 AND lease_owner = $2 AND status = 'running'",
                )
                .bind(id)
                .bind(owner)
                .execute(&self.write)
                .await?
                .rows_affected();
                Ok(n == 1)
            }

            async fn request_cancel(&self, lab_id: &str, id: &str) -> $crate::store::StoreResult<$crate::store::CancelOutcome> {
                use $crate::store::CancelOutcome;
                let now: $crate::store::Fit = match sqlx::query_as(
                    "UPDATE fits SET status = 'cancelled', cancel_requested = TRUE, finished_at_ms = $3, \
                     failure = 'cancelled by request before it started' \
                     WHERE id = $1 AND lab_id = $2 AND status = 'queued' RETURNING *",
                )
                .bind(id)
                .bind(lab_id)
                .bind($crate::store::now_ms())
                .fetch_optional(&self.write)
                .await?
                {
                    Some(f) => return Ok(CancelOutcome::CancelledNow(f)),
                    None => match sqlx::query_as(
                        "UPDATE fits SET cancel_requested = TRUE WHERE id = $1 AND lab_id = $2 AND status = 'running' RETURNING *",
                    )
                    .bind(id)
                    .bind(lab_id)
                    .fetch_optional(&self.write)
                    .await?
                    {
                        Some(f) => return Ok(CancelOutcome::Requested(f)),
                        None => match sqlx::query_as("SELECT * FROM fits WHERE id = $1 AND lab_id = $2")
                            .bind(id)
                            .bind(lab_id)
                            .fetch_optional(&self.write)
                            .await?
                        {
                            Some(f) => f,
                            None => return Ok(CancelOutcome::NotFound),
                        },
                    },
                };
                Ok(CancelOutcome::AlreadyFinished(now))
            }

            async fn fit_counts(&self) -> $crate::store::StoreResult<(i64, i64)> {
                let (q,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM fits WHERE status = 'queued'")
                    .fetch_one(&self.read)
                    .await?;
                let (r,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM fits WHERE status = 'running'")
                    .fetch_one(&self.read)
                    .await?;
                Ok((q, r))
            }

            async fn fits_ahead(&self, created_at_ms: i64, id: &str) -> $crate::store::StoreResult<i64> {
                // The claim's own order: created_at_ms, then id.
                let (n,): (i64,) = sqlx::query_as(
                    "SELECT COUNT(*) FROM fits WHERE status = 'queued' \
                     AND (created_at_ms < $1 OR (created_at_ms = $1 AND id < $2))",
                )
                .bind(created_at_ms)
                .bind(id)
                .fetch_one(&self.read)
                .await?;
                Ok(n)
            }

            async fn get_model(&self, lab_id: &str, id: &str) -> $crate::store::StoreResult<Option<$crate::store::Model>> {
                sqlx::query_as(
                    "SELECT id, lab_id, rig_id, fit_id, family, body, created_at_ms FROM models WHERE id = $1 AND lab_id = $2",
                )
                .bind(id)
                .bind(lab_id)
                .fetch_optional(&self.read)
                .await
            }

            async fn list_models_for_rig(&self, lab_id: &str, rig_id: &str) -> $crate::store::StoreResult<Vec<$crate::store::Model>> {
                sqlx::query_as(
                    "SELECT id, lab_id, rig_id, fit_id, family, body, created_at_ms FROM models \
                     WHERE rig_id = $1 AND lab_id = $2 ORDER BY created_at_ms, id",
                )
                .bind(rig_id)
                .bind(lab_id)
                .fetch_all(&self.read)
                .await
            }

            async fn reserve_idempotency_key(
                &self,
                lab_id: &str,
                route: &str,
                key: &str,
                request_hash: &str,
                expired_before_ms: i64,
            ) -> $crate::store::StoreResult<$crate::store::IdempotencyReservation> {
                let token = $crate::store::new_id();
                let now = $crate::store::now_ms();
                let n = sqlx::query(
                    "INSERT INTO idempotency_keys (lab_id, route, key, request_hash, created_at_ms, reservation) \
                     VALUES ($1, $2, $3, $4, $5, $6) ON CONFLICT (lab_id, route, key) DO NOTHING",
                )
                .bind(lab_id)
                .bind(route)
                .bind(key)
                .bind(request_hash)
                .bind(now)
                .bind(&token)
                .execute(&self.write)
                .await?
                .rows_affected();
                if n == 1 {
                    return Ok($crate::store::IdempotencyReservation::Reserved(token));
                }
                // A reservation of the same request that was never answered
                // and is past its time: its request was cut off. Take it over
                // (one statement, so two retries cannot both win).
                let n = sqlx::query(
                    "UPDATE idempotency_keys SET reservation = $5, created_at_ms = $6 \
                     WHERE lab_id = $1 AND route = $2 AND key = $3 AND request_hash = $4 \
                     AND status_code IS NULL AND created_at_ms < $7",
                )
                .bind(lab_id)
                .bind(route)
                .bind(key)
                .bind(request_hash)
                .bind(&token)
                .bind(now)
                .bind(expired_before_ms)
                .execute(&self.write)
                .await?
                .rows_affected();
                if n == 1 {
                    return Ok($crate::store::IdempotencyReservation::Reserved(token));
                }
                let rec: $crate::store::IdempotencyRecord = sqlx::query_as(
                    "SELECT request_hash, status_code, response_body, location FROM idempotency_keys \
                     WHERE lab_id = $1 AND route = $2 AND key = $3",
                )
                .bind(lab_id)
                .bind(route)
                .bind(key)
                .fetch_one(&self.write)
                .await?;
                Ok($crate::store::IdempotencyReservation::Existing(rec))
            }

            async fn complete_idempotency_key(
                &self,
                lab_id: &str,
                route: &str,
                key: &str,
                token: &str,
                status: i64,
                body: &str,
                location: Option<&str>,
            ) -> $crate::store::StoreResult<bool> {
                let n = sqlx::query(
                    "UPDATE idempotency_keys SET status_code = $5, response_body = $6, location = $7 \
                     WHERE lab_id = $1 AND route = $2 AND key = $3 AND reservation = $4 AND status_code IS NULL",
                )
                .bind(lab_id)
                .bind(route)
                .bind(key)
                .bind(token)
                .bind(status)
                .bind(body)
                .bind(location)
                .execute(&self.write)
                .await?
                .rows_affected();
                Ok(n == 1)
            }

            async fn release_idempotency_key(&self, lab_id: &str, route: &str, key: &str, token: &str) -> $crate::store::StoreResult<()> {
                sqlx::query(
                    "DELETE FROM idempotency_keys WHERE lab_id = $1 AND route = $2 AND key = $3 \
                     AND reservation = $4 AND status_code IS NULL",
                )
                .bind(lab_id)
                .bind(route)
                .bind(key)
                .bind(token)
                .execute(&self.write)
                .await?;
                Ok(())
            }
        }
    };
}

pub(crate) use impl_store;
