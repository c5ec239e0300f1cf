//! The contract every [`Store`] backend must meet.

use stickslip_server::store::*;

async fn lab(s: &DynStore, name: &str) -> String {
    s.ensure_lab(name).await.unwrap().id
}

async fn rig(s: &DynStore, lab_id: &str) -> String {
    let r = Rig {
        id: new_id(),
        lab_id: lab_id.into(),
        name: "cart".into(),
        defaults: r#"{"mass_kg":1.0}"#.into(),
        created_at_ms: now_ms(),
    };
    s.insert_rig(&r).await.unwrap();
    r.id
}

async fn dataset(
    s: &DynStore,
    lab_id: &str,
    rig_id: &str,
    kind: DatasetKind,
    raw: &[u8],
) -> String {
    let d = NewDataset {
        id: new_id(),
        lab_id: lab_id.into(),
        rig_id: rig_id.into(),
        kind,
        content_type: "text/csv".into(),
        raw_body: raw.to_vec(),
        metadata_raw: None,
        experiment: Some("{}".into()),
        created_at_ms: now_ms(),
    };
    s.insert_dataset(&d).await.unwrap();
    d.id
}

async fn fit(
    s: &DynStore,
    lab_id: &str,
    rig_id: &str,
    trace_id: &str,
    created_at_ms: i64,
) -> String {
    let f = NewFit {
        id: new_id(),
        lab_id: lab_id.into(),
        rig_id: rig_id.into(),
        trace_id: trace_id.into(),
        sticking_limits_id: None,
        family: "auto".into(),
        seed: u64::MAX - 7,
        max_evaluations: 100,
        time_budget_ms: 1000,
        created_at_ms,
        request_warnings: None,
    };
    s.insert_fit(&f).await.unwrap();
    f.id
}

/// A lab with a rig, a trace and a queued fit.
async fn setup(s: &DynStore) -> (String, String, String, String) {
    let l = lab(s, "lab-a").await;
    let r = rig(s, &l).await;
    let t = dataset(s, &l, &r, DatasetKind::Trace, b"t,x,u\n0,0,0\n").await;
    let f = fit(s, &l, &r, &t, now_ms()).await;
    (l, r, t, f)
}

fn progress(i: i64) -> Progress {
    Progress {
        iterations: i,
        evaluations: 10 * i,
        best_cost: Some(1.0 / (i as f64 + 1.0)),
        phase: Some("stiction".into()),
    }
}

pub async fn ready_after_migrations(s: DynStore) {
    assert!(s.ready().await.unwrap());
    assert_eq!(s.fit_counts().await.unwrap(), (0, 0));
}

pub async fn labs_and_tokens(s: DynStore) {
    let a = s.ensure_lab("lab-a").await.unwrap();
    let again = s.ensure_lab("lab-a").await.unwrap();
    assert_eq!(a, again, "ensure_lab is idempotent");
    let b = s.ensure_lab("lab-b").await.unwrap();
    assert_ne!(a.id, b.id);
    s.insert_token(&a.id, "hash-a").await.unwrap();
    s.insert_token(&b.id, "hash-b").await.unwrap();
    assert_eq!(s.lab_for_token("hash-a").await.unwrap(), Some(a.id.clone()));
    assert_eq!(s.lab_for_token("hash-b").await.unwrap(), Some(b.id));
    assert_eq!(s.lab_for_token("nope").await.unwrap(), None);
    assert!(
        s.insert_token(&a.id, "hash-a").await.is_err(),
        "a token hash is unique"
    );
}

pub async fn rigs_are_scoped_by_lab(s: DynStore) {
    let a = lab(&s, "a").await;
    let b = lab(&s, "b").await;
    let r1 = rig(&s, &a).await;
    let r2 = rig(&s, &a).await;
    let rb = rig(&s, &b).await;
    assert!(s.get_rig(&a, &r1).await.unwrap().is_some());
    assert!(
        s.get_rig(&b, &r1).await.unwrap().is_none(),
        "another lab's rig reads as absent"
    );
    let ids: Vec<String> = s
        .list_rigs(&a)
        .await
        .unwrap()
        .into_iter()
        .map(|r| r.id)
        .collect();
    assert_eq!(ids.len(), 2);
    assert!(ids.contains(&r1) && ids.contains(&r2) && !ids.contains(&rb));
}

pub async fn datasets_keep_raw_bytes_then_derived(s: DynStore) {
    let l = lab(&s, "a").await;
    let other = lab(&s, "b").await;
    let r = rig(&s, &l).await;
    let raw: Vec<u8> = vec![b'k', b'p', 0xff, 0xfe, b'\r', b'\n', 0];
    let id = dataset(&s, &l, &r, DatasetKind::StickingLimits, &raw).await;
    let d = s.get_dataset(&l, &id).await.unwrap().unwrap();
    assert_eq!(
        d.raw_body, raw,
        "stored verbatim, even when it is not UTF-8"
    );
    assert_eq!(d.kind, "sticking_limits");
    assert!(d.derived.is_none() && d.error.is_none());
    s.set_dataset_result(&id, None, Some("{\"status\":422}"))
        .await
        .unwrap();
    let d = s.get_dataset(&l, &id).await.unwrap().unwrap();
    assert_eq!(d.error.as_deref(), Some("{\"status\":422}"));
    assert_eq!(d.raw_body, raw, "deriving never touches the raw body");
    assert!(s.get_dataset(&other, &id).await.unwrap().is_none());
}

pub async fn dataset_with_result_in_one_call(s: DynStore) {
    let l = lab(&s, "a").await;
    let other = lab(&s, "b").await;
    let r = rig(&s, &l).await;
    let raw: Vec<u8> = vec![b't', b',', 0xff, b'\r', b'\n', 0];
    let d = NewDataset {
        id: new_id(),
        lab_id: l.clone(),
        rig_id: r.clone(),
        kind: DatasetKind::Trace,
        content_type: "text/csv; charset=utf-8".into(),
        raw_body: raw.clone(),
        metadata_raw: Some("{\"initial_state\":null}".into()),
        experiment: Some("{\"mass_kg\":1.0}".into()),
        created_at_ms: 1_700_000_000_123,
    };
    s.insert_dataset_with_result(&d, Some("{\"period_s\":1.5}"), None)
        .await
        .unwrap();
    let got = s.get_dataset(&l, &d.id).await.unwrap().unwrap();
    assert_eq!(got.raw_body, raw, "stored verbatim");
    assert_eq!(got.kind, "trace");
    assert_eq!(got.content_type, d.content_type);
    assert_eq!(got.metadata_raw, d.metadata_raw);
    assert_eq!(got.experiment, d.experiment);
    assert_eq!(got.created_at_ms, d.created_at_ms);
    assert_eq!(got.derived.as_deref(), Some("{\"period_s\":1.5}"));
    assert!(got.error.is_none());
    assert!(s.get_dataset(&other, &d.id).await.unwrap().is_none());

    // A rejected upload is kept, with why it was rejected.
    let bad = NewDataset {
        id: new_id(),
        experiment: None,
        ..d.clone()
    };
    s.insert_dataset_with_result(&bad, None, Some("{\"status\":422}"))
        .await
        .unwrap();
    let got = s.get_dataset(&l, &bad.id).await.unwrap().unwrap();
    assert_eq!(got.raw_body, raw);
    assert!(got.derived.is_none());
    assert_eq!(got.error.as_deref(), Some("{\"status\":422}"));

    // The rig's uploads, without their bodies, this lab's only.
    let list = s.list_datasets_for_rig(&l, &r).await.unwrap();
    assert_eq!(list.len(), 2);
    assert!(list
        .iter()
        .all(|x| x.bytes == raw.len() as i64 && x.kind == "trace"));
    let rejected = list.iter().find(|x| x.id == bad.id).unwrap();
    assert_eq!(rejected.error.as_deref(), Some("{\"status\":422}"));
    assert!(list.iter().find(|x| x.id == d.id).unwrap().error.is_none());
    assert!(s
        .list_datasets_for_rig(&other, &r)
        .await
        .unwrap()
        .is_empty());

    // The same id again fails and leaves the first upload and its result as they were.
    let again = NewDataset {
        raw_body: b"other".to_vec(),
        ..d.clone()
    };
    assert!(s
        .insert_dataset_with_result(&again, None, Some("{\"status\":422}"))
        .await
        .is_err());
    let got = s.get_dataset(&l, &d.id).await.unwrap().unwrap();
    assert_eq!(got.raw_body, raw);
    assert_eq!(got.derived.as_deref(), Some("{\"period_s\":1.5}"));
    assert!(got.error.is_none());
}

pub async fn fit_lifecycle_to_model(s: DynStore) {
    let (l, r, _t, f) = setup(&s).await;
    let got = s.get_fit(&l, &f).await.unwrap().unwrap();
    assert_eq!(got.status(), FitStatus::Queued);
    assert_eq!(
        got.seed_u64(),
        u64::MAX - 7,
        "the seed survives the i64 column bit for bit"
    );
    assert_eq!(s.fit_counts().await.unwrap(), (1, 0));

    let now = now_ms();
    let c = s
        .claim_fit("w1", now, 10_000)
        .await
        .unwrap()
        .expect("claims the queued fit");
    assert_eq!(
        (c.id.as_str(), c.status(), c.attempts),
        (f.as_str(), FitStatus::Running, 1)
    );
    assert_eq!(c.lease_owner.as_deref(), Some("w1"));
    assert!(
        s.claim_fit("w2", now, 10_000).await.unwrap().is_none(),
        "nothing else to claim"
    );
    assert_eq!(s.fit_counts().await.unwrap(), (0, 1));

    let hb = s
        .heartbeat(&f, "w1", &progress(3), now + 20_000)
        .await
        .unwrap();
    assert_eq!(
        hb,
        Heartbeat {
            lease_held: true,
            cancel_requested: false
        }
    );
    let mid = s.get_fit(&l, &f).await.unwrap().unwrap();
    assert_eq!(
        (mid.iterations, mid.evaluations, mid.phase.as_deref()),
        (3, 30, Some("stiction"))
    );

    let m = NewModel {
        id: new_id(),
        lab_id: l.clone(),
        rig_id: r.clone(),
        fit_id: f.clone(),
        family: "stiction".into(),
        body: r#"{"model":{"family":"stiction"}}"#.into(),
        created_at_ms: now_ms(),
    };
    assert!(s.complete_fit(&f, "w1", &progress(5), &m).await.unwrap());
    let done = s.get_fit(&l, &f).await.unwrap().unwrap();
    assert_eq!(done.status(), FitStatus::Succeeded);
    assert_eq!(done.model_id.as_deref(), Some(m.id.as_str()));
    assert!(done.lease_owner.is_none() && done.finished_at_ms.is_some());
    let got = s.get_model(&l, &m.id).await.unwrap().unwrap();
    assert_eq!(got.body, m.body);
    let other = lab(&s, "other").await;
    assert!(s.get_model(&other, &m.id).await.unwrap().is_none());
    let list = s.list_models_for_rig(&l, &r).await.unwrap();
    assert_eq!(list.len(), 1);
    assert!(s.list_models_for_rig(&other, &r).await.unwrap().is_empty());
    assert!(
        !s.complete_fit(&f, "w1", &progress(5), &m).await.unwrap(),
        "a finished fit cannot complete twice"
    );
    assert_eq!(s.fit_counts().await.unwrap(), (0, 0));
}

pub async fn claim_is_exclusive(s: DynStore) {
    let (l, r, t, _f) = setup(&s).await;
    for i in 0..3 {
        fit(&s, &l, &r, &t, now_ms() + 1 + i).await;
    }
    let now = now_ms() + 10;
    let mut handles = Vec::new();
    for w in 0..8 {
        let s = s.clone();
        handles.push(tokio::spawn(async move {
            s.claim_fit(&format!("w{w}"), now, 60_000).await.unwrap()
        }));
    }
    let mut claimed = Vec::new();
    for h in handles {
        if let Some(f) = h.await.unwrap() {
            claimed.push(f.id);
        }
    }
    claimed.sort();
    let n = claimed.len();
    claimed.dedup();
    assert_eq!(n, 4, "four fits, four claims");
    assert_eq!(claimed.len(), 4, "no fit claimed twice");
}

pub async fn expired_lease_is_reclaimed_and_fences_old_owner(s: DynStore) {
    let (l, r, _t, f) = setup(&s).await;
    let t0 = now_ms();
    s.claim_fit("dead", t0, 1_000).await.unwrap().unwrap();
    assert!(
        s.claim_fit("w2", t0 + 500, 1_000).await.unwrap().is_none(),
        "lease still held"
    );
    let again = s
        .claim_fit("w2", t0 + 1_001, 1_000)
        .await
        .unwrap()
        .expect("re-claimed after the lease expired");
    assert_eq!(
        (again.id.as_str(), again.attempts, again.iterations),
        (f.as_str(), 2, 0)
    );
    let hb = s
        .heartbeat(&f, "dead", &progress(1), t0 + 5_000)
        .await
        .unwrap();
    assert!(!hb.lease_held, "the old owner learns it lost the lease");
    let m = NewModel {
        id: new_id(),
        lab_id: l.clone(),
        rig_id: r,
        fit_id: f.clone(),
        family: "coulomb".into(),
        body: "{}".into(),
        created_at_ms: now_ms(),
    };
    assert!(
        !s.complete_fit(&f, "dead", &progress(1), &m).await.unwrap(),
        "the old owner cannot write a result"
    );
    assert!(!s
        .finish_fit(&f, "dead", FitStatus::Failed, &progress(1), Some("x"))
        .await
        .unwrap());
    assert!(s
        .finish_fit(&f, "w2", FitStatus::Failed, &progress(2), Some("boom"))
        .await
        .unwrap());
    let got = s.get_fit(&l, &f).await.unwrap().unwrap();
    assert_eq!(
        (got.status(), got.failure.as_deref()),
        (FitStatus::Failed, Some("boom"))
    );
    assert!(s.get_model(&l, &m.id).await.unwrap().is_none());
}

pub async fn cancel_queued_running_finished(s: DynStore) {
    let (l, r, t, f1) = setup(&s).await;
    let other = lab(&s, "other").await;
    assert_eq!(
        s.request_cancel(&other, &f1).await.unwrap(),
        CancelOutcome::NotFound
    );
    match s.request_cancel(&l, &f1).await.unwrap() {
        CancelOutcome::CancelledNow(f) => assert_eq!(f.status(), FitStatus::Cancelled),
        o => panic!("queued fit: {o:?}"),
    }
    assert!(
        s.claim_fit("w", now_ms(), 1000).await.unwrap().is_none(),
        "a cancelled fit is never claimed"
    );

    let f2 = fit(&s, &l, &r, &t, now_ms()).await;
    s.claim_fit("w", now_ms(), 60_000).await.unwrap().unwrap();
    match s.request_cancel(&l, &f2).await.unwrap() {
        CancelOutcome::Requested(f) => {
            assert!(f.cancel_requested && f.status() == FitStatus::Running)
        }
        o => panic!("running fit: {o:?}"),
    }
    let hb = s
        .heartbeat(&f2, "w", &progress(1), now_ms() + 60_000)
        .await
        .unwrap();
    assert_eq!(
        hb,
        Heartbeat {
            lease_held: true,
            cancel_requested: true
        }
    );
    assert!(s
        .finish_fit(
            &f2,
            "w",
            FitStatus::Cancelled,
            &progress(1),
            Some("cancelled")
        )
        .await
        .unwrap());
    match s.request_cancel(&l, &f2).await.unwrap() {
        CancelOutcome::AlreadyFinished(f) => assert_eq!(f.status(), FitStatus::Cancelled),
        o => panic!("finished fit: {o:?}"),
    }
}

pub async fn release_requeues(s: DynStore) {
    let (l, _r, _t, f) = setup(&s).await;
    s.claim_fit("w", now_ms(), 60_000).await.unwrap().unwrap();
    assert!(!s.release_fit(&f, "someone-else").await.unwrap());
    assert!(s.release_fit(&f, "w").await.unwrap());
    let got = s.get_fit(&l, &f).await.unwrap().unwrap();
    assert_eq!(
        (got.status(), got.attempts, got.lease_owner.clone()),
        (FitStatus::Queued, 0, None)
    );
    let again = s.claim_fit("w2", now_ms(), 60_000).await.unwrap().unwrap();
    assert_eq!((again.id, again.attempts), (f, 1));
}

fn reserved(r: IdempotencyReservation) -> String {
    match r {
        IdempotencyReservation::Reserved(token) => token,
        o => panic!("expected a reservation, got {o:?}"),
    }
}

/// Reservations made before this are expired; none is, here.
const NOT_EXPIRED: i64 = 0;

pub async fn idempotency_keys(s: DynStore) {
    let a = lab(&s, "a").await;
    let b = lab(&s, "b").await;
    let t1 = reserved(
        s.reserve_idempotency_key(&a, "POST /v1/fits", "k1", "h1", NOT_EXPIRED)
            .await
            .unwrap(),
    );
    match s
        .reserve_idempotency_key(&a, "POST /v1/fits", "k1", "h1", NOT_EXPIRED)
        .await
        .unwrap()
    {
        IdempotencyReservation::Existing(rec) => assert!(rec.status_code.is_none(), "in flight"),
        o => panic!("{o:?}"),
    }
    let tb = reserved(
        s.reserve_idempotency_key(&b, "POST /v1/fits", "k1", "h1", NOT_EXPIRED)
            .await
            .unwrap(),
    );
    reserved(
        s.reserve_idempotency_key(&a, "POST /v1/rigs", "k1", "h1", NOT_EXPIRED)
            .await
            .unwrap(),
    );
    assert!(s
        .complete_idempotency_key(
            &a,
            "POST /v1/fits",
            "k1",
            &t1,
            202,
            "{\"id\":1}",
            Some("/v1/fits/1"),
        )
        .await
        .unwrap());
    match s
        .reserve_idempotency_key(&a, "POST /v1/fits", "k1", "h2", NOT_EXPIRED)
        .await
        .unwrap()
    {
        IdempotencyReservation::Existing(rec) => {
            assert_eq!(rec.request_hash, "h1");
            assert_eq!(rec.status_code, Some(202));
            assert_eq!(rec.response_body.as_deref(), Some("{\"id\":1}"));
            assert_eq!(rec.location.as_deref(), Some("/v1/fits/1"));
        }
        o => panic!("{o:?}"),
    }
    s.release_idempotency_key(&b, "POST /v1/fits", "k1", &tb)
        .await
        .unwrap();
    reserved(
        s.reserve_idempotency_key(&b, "POST /v1/fits", "k1", "h9", NOT_EXPIRED)
            .await
            .unwrap(),
    );
    s.release_idempotency_key(&a, "POST /v1/fits", "k1", &t1)
        .await
        .unwrap();
    assert!(
        matches!(
            s.reserve_idempotency_key(&a, "POST /v1/fits", "k1", "h1", i64::MAX)
                .await
                .unwrap(),
            IdempotencyReservation::Existing(_)
        ),
        "a completed key is never released, nor expires"
    );
}

/// A reservation left unanswered (its request was cut off) expires: a retry
/// of the same request takes it over, and the old holder can then neither
/// complete nor release it.
pub async fn idempotency_reservation_expires(s: DynStore) {
    let a = lab(&s, "a").await;
    let old = reserved(
        s.reserve_idempotency_key(&a, "POST /v1/fits", "k", "h", NOT_EXPIRED)
            .await
            .unwrap(),
    );
    // Not yet expired: still in flight.
    assert!(matches!(
        s.reserve_idempotency_key(&a, "POST /v1/fits", "k", "h", now_ms() - 60_000)
            .await
            .unwrap(),
        IdempotencyReservation::Existing(_)
    ));
    // Another request under the same key never takes it over.
    assert!(matches!(
        s.reserve_idempotency_key(&a, "POST /v1/fits", "k", "other", i64::MAX)
            .await
            .unwrap(),
        IdempotencyReservation::Existing(_)
    ));
    // Expired: the retry runs.
    let new = reserved(
        s.reserve_idempotency_key(&a, "POST /v1/fits", "k", "h", i64::MAX)
            .await
            .unwrap(),
    );
    assert_ne!(old, new);
    // The old holder is fenced off.
    assert!(!s
        .complete_idempotency_key(&a, "POST /v1/fits", "k", &old, 201, "{\"old\":1}", None)
        .await
        .unwrap());
    s.release_idempotency_key(&a, "POST /v1/fits", "k", &old)
        .await
        .unwrap();
    assert!(s
        .complete_idempotency_key(&a, "POST /v1/fits", "k", &new, 201, "{\"new\":1}", None)
        .await
        .unwrap());
    match s
        .reserve_idempotency_key(&a, "POST /v1/fits", "k", "h", i64::MAX)
        .await
        .unwrap()
    {
        IdempotencyReservation::Existing(rec) => {
            assert_eq!(rec.response_body.as_deref(), Some("{\"new\":1}"))
        }
        o => panic!("{o:?}"),
    }
}
