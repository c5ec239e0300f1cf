//! Bearer tokens per lab.
//!
//! A token is `sst_` followed by 64 hex digits (256 random bits). Only its
//! SHA-256 is stored; `stickslip token create` prints the token once. The
//! [`AuthLab`] extractor resolves `Authorization: Bearer <token>` to the lab
//! (with a short in-memory cache of hashes, so that uploads at hundreds per
//! second do not each read the tokens table).

use std::collections::HashMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use axum::extract::FromRequestParts;
use axum::http::header::AUTHORIZATION;
use axum::http::request::Parts;
use rand::RngCore;
use sha2::{Digest, Sha256};

use crate::app::AppState;
use crate::error::ApiError;

pub const TOKEN_PREFIX: &str = "sst_";

/// A new random token (shown once, never stored).
pub fn generate_token() -> String {
    let mut bytes = [0u8; 32];
    rand::rngs::OsRng.fill_bytes(&mut bytes);
    format!("{TOKEN_PREFIX}{}", hex::encode(bytes))
}

/// What the database stores: hex SHA-256 of the token.
pub fn hash_token(token: &str) -> String {
    hex::encode(Sha256::digest(token.as_bytes()))
}

/// Cache of token hash → lab id.
#[derive(Default)]
pub struct TokenCache {
    entries: Mutex<HashMap<String, (String, Instant)>>,
}

const CACHE_TTL: Duration = Duration::from_secs(60);

impl TokenCache {
    fn get(&self, hash: &str) -> Option<String> {
        let map = self.entries.lock().ok()?;
        map.get(hash)
            .filter(|(_, t)| t.elapsed() < CACHE_TTL)
            .map(|(lab, _)| lab.clone())
    }
    fn put(&self, hash: String, lab: String) {
        if let Ok(mut map) = self.entries.lock() {
            if map.len() > 10_000 {
                map.clear();
            }
            map.insert(hash, (lab, Instant::now()));
        }
    }
}

/// The lab the request's bearer token belongs to.
#[derive(Debug, Clone)]
pub struct AuthLab {
    pub lab_id: String,
}

impl FromRequestParts<AppState> for AuthLab {
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut Parts,
        state: &AppState,
    ) -> Result<Self, Self::Rejection> {
        let Some(value) = parts.headers.get(AUTHORIZATION) else {
            return Err(ApiError::unauthorized(
                "missing `Authorization: Bearer <token>` header",
                false,
            ));
        };
        let value = value
            .to_str()
            .map_err(|_| ApiError::unauthorized("malformed Authorization header", true))?;
        let token = value
            .strip_prefix("Bearer ")
            .or_else(|| value.strip_prefix("bearer "))
            .map(str::trim)
            .filter(|t| !t.is_empty())
            .ok_or_else(|| {
                ApiError::unauthorized("expected `Authorization: Bearer <token>`", true)
            })?;
        let hash = hash_token(token);
        if let Some(lab_id) = state.tokens.get(&hash) {
            return Ok(AuthLab { lab_id });
        }
        match state.store.lab_for_token(&hash).await? {
            Some(lab_id) => {
                state.tokens.put(hash, lab_id.clone());
                Ok(AuthLab { lab_id })
            }
            None => Err(ApiError::unauthorized("unknown or revoked token", true)),
        }
    }
}
