//! What every handler shares: [`AppState`] and the caches. A leaf module:
//! it depends on the store, the config, the job registry and the wire
//! types, never on the handlers or the application.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use tokio::sync::{watch, Notify};

use crate::config::ServeConfig;
use crate::jobs::Registry;
use crate::store::{DynStore, Rig};
use crate::wire::rig::RigDefaults;

/// Shared by every handler.
#[derive(Clone)]
pub struct AppState {
    pub store: DynStore,
    pub config: Arc<ServeConfig>,
    pub registry: Arc<Registry>,
    /// Wakes idle workers when a fit is queued.
    pub wake: Arc<Notify>,
    pub rigs: Arc<RigCache>,
    pub metrics: crate::metrics::Metrics,
    /// `true` once shutdown has begun (ends SSE streams).
    pub shutdown: watch::Receiver<bool>,
}

/// A stored rig with its defaults read.
#[derive(Debug, Clone, PartialEq)]
pub struct KnownRig {
    pub id: String,
    pub lab_id: String,
    pub name: String,
    pub defaults: RigDefaults,
    pub created_at_ms: i64,
}

impl TryFrom<Rig> for KnownRig {
    type Error = serde_json::Error;

    /// Reads a stored row; its defaults were validated when it was created.
    fn try_from(r: Rig) -> Result<Self, Self::Error> {
        Ok(KnownRig {
            defaults: serde_json::from_str(&r.defaults)?,
            id: r.id,
            lab_id: r.lab_id,
            name: r.name,
            created_at_ms: r.created_at_ms,
        })
    }
}

/// Rigs already read, by id.
///
/// Sound because a rig row is immutable: the API and the CLI only ever
/// insert rigs (no update, no delete; datasets, fits and models reference
/// them), so a row once read stays exactly what the database holds, in this
/// process and in any other instance sharing the database. Only rigs that
/// were found are kept: a rig created a moment ago (here or by another
/// instance) is never answered as missing. Should rigs ever become editable
/// or deletable, this cache needs an invalidation first.
#[derive(Default)]
pub struct RigCache {
    entries: Mutex<HashMap<String, Arc<KnownRig>>>,
}

/// Enough for every rig of a large deployment; past it the map starts over
/// rather than grow without bound.
const RIG_CACHE_MAX: usize = 10_000;

impl RigCache {
    pub fn get(&self, id: &str) -> Option<Arc<KnownRig>> {
        self.entries.lock().ok()?.get(id).cloned()
    }
    pub fn put(&self, rig: Arc<KnownRig>) {
        if let Ok(mut map) = self.entries.lock() {
            if map.len() >= RIG_CACHE_MAX {
                map.clear();
            }
            map.insert(rig.id.clone(), rig);
        }
    }
}
