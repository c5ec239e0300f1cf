//! The contract of the newest-first lists and the queue position.

use stickslip_server::store::*;

async fn setup(s: &DynStore, lab: &str) -> (String, String) {
    let l = s.ensure_lab(lab).await.unwrap().id;
    let r = Rig {
        id: new_id(),
        lab_id: l.clone(),
        name: "cart".into(),
        defaults: r#"{"mass_kg":1.0}"#.into(),
        created_at_ms: now_ms(),
    };
    s.insert_rig(&r).await.unwrap();
    (l, r.id)
}

fn new_dataset(l: &str, r: &str, kind: DatasetKind, at: i64) -> NewDataset {
    NewDataset {
        id: new_id(),
        lab_id: l.into(),
        rig_id: r.into(),
        kind,
        content_type: "text/csv".into(),
        raw_body: b"t,x,u\n".to_vec(),
        metadata_raw: None,
        experiment: None,
        created_at_ms: at,
    }
}

fn new_fit(l: &str, r: &str, t: &str, at: i64) -> NewFit {
    NewFit {
        id: new_id(),
        lab_id: l.into(),
        rig_id: r.into(),
        trace_id: t.into(),
        sticking_limits_id: None,
        family: "auto".into(),
        seed: 0,
        max_evaluations: 10,
        time_budget_ms: 1000,
        created_at_ms: at,
        request_warnings: Some(r#"[{"code":"time_budget_capped","message":"m"}]"#.into()),
    }
}

pub async fn lists_are_newest_first_and_paged(s: DynStore) {
    let (l, r) = setup(&s, "lab-a").await;
    let (other, other_rig) = setup(&s, "lab-b").await;
    let mut traces = Vec::new();
    for at in [1000, 2000, 2000, 3000] {
        let d = new_dataset(&l, &r, DatasetKind::Trace, at);
        s.insert_dataset_with_result(&d, (at != 3000).then_some("{}"), None)
            .await
            .unwrap();
        traces.push(d);
    }
    let limits = new_dataset(&l, &r, DatasetKind::StickingLimits, 1500);
    s.insert_dataset_with_result(&limits, None, Some("{}"))
        .await
        .unwrap();
    s.insert_dataset(&new_dataset(&other, &other_rig, DatasetKind::Trace, 5000))
        .await
        .unwrap();
    // Newest first; equal times by id, descending, as the cursor runs.
    let mut want: Vec<&NewDataset> = traces.iter().collect();
    want.sort_by(|a, b| (b.created_at_ms, &b.id).cmp(&(a.created_at_ms, &a.id)));
    let first = s
        .list_datasets(&l, &r, "trace", &Cursor::start(), 3)
        .await
        .unwrap();
    let ids: Vec<&str> = first.iter().map(|d| d.id.as_str()).collect();
    let want_ids: Vec<&str> = want.iter().map(|d| d.id.as_str()).collect();
    assert_eq!(ids, want_ids[..3]);
    assert!(!first[0].accepted && !first[0].rejected, "no result yet");
    assert!(first[1].accepted);
    let last = &first[2];
    let rest = s
        .list_datasets(
            &l,
            &r,
            "trace",
            &Cursor {
                created_at_ms: last.created_at_ms,
                id: last.id.clone(),
            },
            3,
        )
        .await
        .unwrap();
    assert_eq!(rest.len(), 1);
    assert_eq!(rest[0].id, want_ids[3]);
    let sl = s
        .list_datasets(&l, &r, "sticking_limits", &Cursor::start(), 10)
        .await
        .unwrap();
    assert_eq!((sl.len(), sl[0].rejected), (1, true));
    // Another lab sees none of them.
    let none = s
        .list_datasets(&other, &r, "trace", &Cursor::start(), 10)
        .await
        .unwrap();
    assert!(none.is_empty());

    let f1 = new_fit(&l, &r, &traces[0].id, 10);
    let f2 = new_fit(&l, &r, &traces[0].id, 20);
    s.insert_fit(&f1).await.unwrap();
    s.insert_fit(&f2).await.unwrap();
    let fits = s.list_fits(&l, &Cursor::start(), 10).await.unwrap();
    assert_eq!(
        fits.iter().map(|f| f.id.as_str()).collect::<Vec<_>>(),
        [f2.id.as_str(), f1.id.as_str()]
    );
    assert_eq!(fits[0].request_warnings, f2.request_warnings);
    assert!(s
        .list_fits(&other, &Cursor::start(), 10)
        .await
        .unwrap()
        .is_empty());
    assert_eq!(s.fits_ahead(f1.created_at_ms, &f1.id).await.unwrap(), 0);
    assert_eq!(s.fits_ahead(f2.created_at_ms, &f2.id).await.unwrap(), 1);
}

/// The start-up sweep's query: raw rows without a result (a crash between the
/// two commits), older than its cut-off, oldest first; once a result is
/// stored, the row is no longer found.
pub async fn datasets_without_result_for_the_sweep(s: DynStore) {
    let l = s.ensure_lab("sweep").await.unwrap().id;
    let r = Rig {
        id: new_id(),
        lab_id: l.clone(),
        name: "cart".into(),
        defaults: "{}".into(),
        created_at_ms: 1,
    };
    s.insert_rig(&r).await.unwrap();
    let orphan_old = new_dataset(&l, &r.id, DatasetKind::Trace, 1000);
    let orphan_older = new_dataset(&l, &r.id, DatasetKind::StickingLimits, 500);
    let orphan_new = new_dataset(&l, &r.id, DatasetKind::Trace, 9000);
    let done = new_dataset(&l, &r.id, DatasetKind::Trace, 800);
    let rejected = new_dataset(&l, &r.id, DatasetKind::Trace, 700);
    for d in [&orphan_old, &orphan_older, &orphan_new] {
        s.insert_dataset(d).await.unwrap();
    }
    s.insert_dataset_with_result(&done, Some("{}"), None)
        .await
        .unwrap();
    s.insert_dataset_with_result(&rejected, None, Some("{}"))
        .await
        .unwrap();
    let mine = |rows: Vec<(String, String)>| -> Vec<String> {
        rows.into_iter()
            .filter(|(lab, _)| *lab == l)
            .map(|(_, id)| id)
            .collect()
    };
    let found = mine(s.datasets_without_result(5000, 100).await.unwrap());
    assert_eq!(found, vec![orphan_older.id.clone(), orphan_old.id.clone()]);
    assert_eq!(s.datasets_without_result(5000, 1).await.unwrap().len(), 1);
    s.set_dataset_result(&orphan_older.id, None, Some("{}"))
        .await
        .unwrap();
    let found = mine(s.datasets_without_result(10_000, 100).await.unwrap());
    assert_eq!(found, vec![orphan_old.id.clone(), orphan_new.id.clone()]);
}
