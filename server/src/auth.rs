//! Bearer tokens per lab.
//!
//! A token is `sst_` followed by 64 hex digits (256 random bits). Only its
//! SHA-256 is stored; `stickslip token create` prints the token once. The
//! [`AuthLab`] extractor resolves `Authorization: Bearer <token>` to the lab.
//! Every request reads the token's row (one indexed read): nothing is
//! cached, so `stickslip token revoke` takes effect at once, in every
//! instance sharing the database.

use axum::extract::FromRequestParts;
use axum::http::header::AUTHORIZATION;
use axum::http::request::Parts;
use rand::RngCore;
use sha2::{Digest, Sha256};

use crate::error::ApiError;
use crate::state::AppState;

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
        // The scheme is case-insensitive (RFC 9110 §11.1).
        let token = value
            .trim_start()
            .split_once(' ')
            .filter(|(scheme, _)| scheme.eq_ignore_ascii_case("bearer"))
            .map(|(_, t)| t.trim())
            .filter(|t| !t.is_empty())
            .ok_or_else(|| {
                ApiError::unauthorized("expected `Authorization: Bearer <token>`", true)
            })?;
        match state.store.lab_for_token(&hash_token(token)).await? {
            Some(lab_id) => Ok(AuthLab { lab_id }),
            None => Err(ApiError::unauthorized("unknown or revoked token", true)),
        }
    }
}
