use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::Path;

use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, MessageStream, Summary, WriteOptions};
use serde_json::Value;

use super::*;

fn meta() -> TrajMeta {
    TrajMeta {
        run_key: "pendulum-pdp-1a2b".into(),
        env: "pendulum".into(),
        method: "pdp".into(),
        dt: 0.05,
        states: vec!["q".into(), "dq".into()],
        controls: vec!["tau".into()],
    }
}

/// A deterministic trajectory with `steps` controls.
fn record(index: u64, steps: usize) -> TrajectoryRecord {
    let s = index as f64;
    TrajectoryRecord {
        index,
        t: (0..=steps).map(|k| k as f64 * 0.05).collect(),
        x: (0..=steps)
            .map(|k| vec![(s + k as f64).sin(), (s * 0.3 + k as f64).cos() / 3.0])
            .collect(),
        u: (0..steps).map(|k| vec![(k as f64 - s).tanh()]).collect(),
        costate: Some((0..steps).map(|k| vec![k as f64 * 1e-3, -s]).collect()),
        cost: Some(1.0 / (1.0 + s)),
        loss: Some(s * 0.25),
    }
}

/// Equality where every non-finite number equals NaN (what the file keeps of it).
fn same(a: &TrajectoryRecord, b: &TrajectoryRecord) -> bool {
    fn f(a: f64, b: f64) -> bool {
        // Both non-finite: equal when one is the NaN the other was read back as.
        a == b || (!a.is_finite() && !b.is_finite() && (a.is_nan() || b.is_nan()))
    }
    fn rows(a: &[Vec<f64>], b: &[Vec<f64>]) -> bool {
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .all(|(r, s)| r.len() == s.len() && r.iter().zip(s).all(|(&x, &y)| f(x, y)))
    }
    let opt = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(x), Some(y)) => f(x, y),
        (None, None) => true,
        _ => false,
    };
    a.index == b.index
        && a.t.len() == b.t.len()
        && a.t.iter().zip(&b.t).all(|(&x, &y)| f(x, y))
        && rows(&a.x, &b.x)
        && rows(&a.u, &b.u)
        && match (&a.costate, &b.costate) {
            (Some(c), Some(d)) => rows(c, d),
            (None, None) => true,
            _ => false,
        }
        && opt(a.cost, b.cost)
        && opt(a.loss, b.loss)
}

fn assert_prefix(got: &[(Channel, TrajectoryRecord)], all: &[(Channel, TrajectoryRecord)]) {
    assert!(
        got.len() <= all.len(),
        "{} > {} records",
        got.len(),
        all.len()
    );
    for (k, ((c, r), (d, s))) in got.iter().zip(all).enumerate() {
        assert_eq!(c, d, "channel of record {k}");
        assert!(same(r, s), "record {k} differs:\n{r:?}\n{s:?}");
    }
}

/// Writes `recs` to `path` and finishes the file.
fn write_file(path: &Path, recs: &[(Channel, TrajectoryRecord)]) {
    let mut w = TrajectoryWriter::create(path, &meta()).unwrap();
    for (c, r) in recs {
        w.write(*c, r).unwrap();
    }
    w.finish().unwrap();
}

/// Two demonstrations, `iterates` iterates and a final trajectory, with non-finite values.
fn run_records(iterates: u64, steps: usize) -> Vec<(Channel, TrajectoryRecord)> {
    let mut recs = vec![
        (Channel::Demonstration, record(0, steps)),
        (Channel::Demonstration, record(1, steps)),
    ];
    for i in 0..iterates {
        let mut r = record(i, steps);
        if i == 1 {
            r.x[1][0] = f64::NAN;
            r.t[0] = f64::INFINITY;
            r.cost = Some(f64::NEG_INFINITY);
            r.loss = None;
            r.costate = None;
        }
        recs.push((Channel::Iterate, r));
    }
    let mut fin = record(iterates, steps);
    fin.u[0][0] = f64::NAN;
    recs.push((Channel::Final, fin));
    recs
}

#[test]
fn round_trip_of_all_three_channels() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("trajectories.mcap");
    let recs = run_records(5, 10);
    write_file(&path, &recs);

    let file = read_trajectories(&path).unwrap();
    assert!(file.complete);
    assert_eq!(file.meta, meta());
    assert_eq!(file.records.len(), recs.len());
    assert_prefix(&file.records, &recs);
    assert_eq!(file.on(Channel::Demonstration).count(), 2);
    assert_eq!(file.on(Channel::Iterate).count(), 5);
    assert_eq!(file.on(Channel::Final).count(), 1);
    // null → NaN, and a null cost is Some(NaN), not None.
    let it1 = file.on(Channel::Iterate).nth(1).unwrap();
    assert!(it1.x[1][0].is_nan() && it1.t[0].is_nan());
    assert!(it1.cost.unwrap().is_nan());
    assert_eq!((it1.loss, it1.costate.is_none()), (None, true));
    assert!(file.on(Channel::Final).next().unwrap().u[0][0].is_nan());
}

#[test]
fn messages_are_json_with_named_rows_and_null_for_non_finite() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.mcap");
    write_file(&path, &run_records(3, 4));
    let buf = std::fs::read(&path).unwrap();
    let mut iterates = Vec::new();
    for m in MessageStream::new(&buf).unwrap() {
        let m = m.unwrap();
        assert_eq!(m.channel.message_encoding, "json");
        let v: Value = serde_json::from_slice(&m.data).unwrap();
        for key in ["index", "t", "x", "u"] {
            assert!(v.get(key).is_some(), "no {key} in {v}");
        }
        assert!(v["x"][0].as_object().unwrap().contains_key("dq"), "{v}");
        assert!(v["u"][0].as_object().unwrap().contains_key("tau"), "{v}");
        if m.channel.topic == "/iterates" {
            iterates.push((m.sequence, m.log_time, m.publish_time, v));
        }
    }
    assert_eq!(iterates.len(), 3);
    for (k, (seq, log, publish, v)) in iterates.iter().enumerate() {
        assert_eq!(*seq, k as u32);
        assert_eq!((*log, *publish), (k as u64 * 1_000_000, *log));
        if k == 1 {
            assert!(v["x"][1]["q"].is_null() && v["t"][0].is_null() && v["cost"].is_null());
            assert!(v.get("loss").is_none() && v.get("costate").is_none());
        }
    }
}

#[test]
fn log_times_increase_and_the_final_comes_last() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.mcap");
    // Iterates out of order and a final with a small index.
    let recs = vec![
        (Channel::Demonstration, record(0, 2)),
        (Channel::Demonstration, record(0, 2)),
        (Channel::Iterate, record(7, 2)),
        (Channel::Iterate, record(3, 2)),
        (Channel::Final, record(0, 2)),
    ];
    write_file(&path, &recs);
    let buf = std::fs::read(&path).unwrap();
    let times: Vec<(String, u64)> = MessageStream::new(&buf)
        .unwrap()
        .map(|m| m.unwrap())
        .map(|m| (m.channel.topic.clone(), m.log_time))
        .collect();
    let expect = [
        ("/demonstrations", 0),
        ("/demonstrations", 1),
        ("/iterates", 7_000_000),
        ("/iterates", 7_000_001),
        ("/final", 8_000_001),
    ];
    let expect: Vec<(String, u64)> = expect.iter().map(|(t, n)| (t.to_string(), *n)).collect();
    assert_eq!(times, expect);
}

#[test]
fn summary_has_chunk_indexes_statistics_and_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.mcap");
    let recs = run_records(40, 5);
    write_file(&path, &recs);
    let buf = std::fs::read(&path).unwrap();
    let summary = Summary::read(&buf).unwrap().expect("a summary section");

    let stats = summary.stats.as_ref().expect("statistics");
    assert_eq!(stats.message_count, recs.len() as u64);
    assert_eq!(stats.channel_count, 3);
    assert_eq!(stats.metadata_count, 1);
    let by_topic: BTreeMap<String, u64> = stats
        .channel_message_counts
        .iter()
        .map(|(id, n)| (summary.channels[id].topic.clone(), *n))
        .collect();
    let expect: BTreeMap<String, u64> = [("/demonstrations", 2), ("/iterates", 40), ("/final", 1)]
        .into_iter()
        .map(|(t, n)| (t.to_string(), n))
        .collect();
    assert_eq!(by_topic, expect);

    // One chunk per demonstration and per CHUNK_MAX_MESSAGES iterates; the final closes the
    // chunk of the last 8 iterates.
    assert_eq!(CHUNK_MAX_MESSAGES, 16);
    assert_eq!(summary.chunk_indexes.len(), 2 + 3);
    assert_eq!(stats.chunk_count as usize, summary.chunk_indexes.len());
    assert!(summary
        .chunk_indexes
        .iter()
        .all(|c| c.compression == "zstd"));
    assert_eq!(summary.metadata_indexes.len(), 1);
    assert_eq!(summary.metadata_indexes[0].name, "oclab");
    let m = mcap::read::metadata(&buf, &summary.metadata_indexes[0]).unwrap();
    assert_eq!(m.metadata["states"], r#"["q","dq"]"#);
    assert_eq!(m.metadata["dt"], "0.05");
}

/// The parts of Foxglove's JSON Schema parser that reject a schema: an object root, and for
/// every property one `type` string among those it maps; arrays of numbers or objects only.
fn foxglove_accepts(schema: &Value) -> Result<(), String> {
    if schema["type"] != "object" {
        return Err(format!("not an object: {schema}"));
    }
    let props = schema["properties"].as_object().ok_or("no properties")?;
    for (name, p) in props {
        match p["type"].as_str() {
            Some("boolean" | "string" | "number" | "integer") => {}
            Some("object") => foxglove_accepts(p)?,
            Some("array") => match p["items"]["type"].as_str() {
                Some("boolean" | "string" | "number" | "integer") => {}
                Some("object") => foxglove_accepts(&p["items"])?,
                other => return Err(format!("{name}: array of {other:?}")),
            },
            other => return Err(format!("{name}: type {other:?}")),
        }
    }
    Ok(())
}

#[test]
fn schemas_are_json_schema_naming_the_variables() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.mcap");
    write_file(&path, &run_records(1, 2));
    let buf = std::fs::read(&path).unwrap();
    let summary = Summary::read(&buf).unwrap().unwrap();
    assert_eq!(summary.channels.len(), 3);
    for channel in summary.channels.values() {
        let schema = channel.schema.as_ref().expect("a schema");
        assert_eq!(schema.encoding, "jsonschema");
        let text = std::str::from_utf8(&schema.data).unwrap();
        let v: Value = serde_json::from_str(text).expect("valid JSON");
        assert_eq!(v["$schema"], "https://json-schema.org/draft/2020-12/schema");
        assert!(
            v["title"].as_str().unwrap().contains("states [q, dq]"),
            "{v}"
        );
        assert!(
            v["description"].as_str().unwrap().contains("pendulum"),
            "{v}"
        );
        let x = &v["properties"]["x"]["items"];
        assert_eq!(x["description"], "state [q, dq]");
        assert_eq!(x["required"], serde_json::json!(["q", "dq"]));
        assert!(x["properties"]["dq"]["type"] == "number");
        let u = &v["properties"]["u"]["items"];
        assert_eq!(u["description"], "control [tau]");
        assert!(v["properties"]["costate"]["items"]["properties"]["q"].is_object());
        foxglove_accepts(&v).unwrap();
    }
}

/// Messages in each chunk of a complete file, and where each chunk ends.
fn chunk_ends(buf: &[u8]) -> Vec<(u64, usize)> {
    let summary = Summary::read(buf).unwrap().unwrap();
    let mut chunks = summary.chunk_indexes.clone();
    chunks.sort_by_key(|c| c.chunk_start_offset);
    chunks
        .iter()
        .map(|c| {
            let n = summary.stream_chunk(buf, c).unwrap().count();
            (c.chunk_start_offset + c.chunk_length, n)
        })
        .collect()
}

#[test]
fn a_cut_off_file_reads_up_to_its_last_complete_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full.mcap");
    let recs = run_records(50, 12);
    write_file(&full, &recs);
    let buf = std::fs::read(&full).unwrap();
    let ends = chunk_ends(&buf);
    assert!(ends.len() >= 5, "{ends:?}");
    let summary = Summary::read(&buf).unwrap().unwrap();
    let m = &summary.metadata_indexes[0];
    let meta_end = (m.offset + m.length) as usize;

    let mut cuts: Vec<usize> = (0..400.min(buf.len())).collect();
    cuts.extend((400..buf.len()).step_by(113));
    cuts.extend(
        ends.iter()
            .flat_map(|&(e, _)| [e as usize - 1, e as usize, e as usize + 1]),
    );
    cuts.extend([buf.len() - 1, buf.len()]);
    cuts.sort_unstable();
    cuts.dedup();

    let cut = dir.path().join("cut.mcap");
    let (mut incomplete, mut partial, mut last_len) = (0, 0, 0);
    for &n in cuts.iter().filter(|&&n| n <= buf.len()) {
        std::fs::write(&cut, &buf[..n]).unwrap();
        match read_trajectories(&cut) {
            Ok(file) => {
                assert!(n >= meta_end, "cut at {n}: read a cut metadata record");
                assert_eq!(file.complete, n == buf.len(), "cut at {n}");
                assert_eq!(file.meta, meta(), "cut at {n}");
                assert_prefix(&file.records, &recs);
                assert!(
                    file.records.len() >= last_len,
                    "cut at {n}: records went down"
                );
                last_len = file.records.len();
                // Exactly the messages of the chunks that end before the cut.
                let expect: usize = ends
                    .iter()
                    .filter(|&&(e, _)| e as usize <= n)
                    .map(|&(_, k)| k)
                    .sum();
                assert_eq!(file.records.len(), expect, "cut at {n}");
                if !file.complete && !file.records.is_empty() {
                    partial += 1;
                }
            }
            Err(TrajLogError::Incomplete { path }) => {
                assert_eq!(path, cut);
                assert_eq!(
                    last_len, 0,
                    "cut at {n}: metadata lost after records were read"
                );
                assert!(
                    n < meta_end,
                    "cut at {n}: the metadata record ends at {meta_end}"
                );
                incomplete += 1;
            }
            Err(e) => panic!("cut at {n}: {e}"),
        }
    }
    assert!(incomplete > 0 && partial > 10, "{incomplete} {partial}");
    assert_eq!(last_len, recs.len());
}

/// Writes what a killed writer leaves: closed chunks, then an open chunk whose header is still
/// the writer's placeholder. Uses the same records as [`TrajectoryWriter`].
fn killed_file(compression: Option<Compression>, closed: u64, open: u64) -> Vec<u8> {
    let meta = meta();
    let mut w = WriteOptions::new()
        .compression(compression)
        .compression_threads(0)
        .chunk_size(None)
        .create(Cursor::new(Vec::new()))
        .unwrap();
    w.write_metadata(&Metadata {
        name: "oclab".into(),
        metadata: wire::meta_to_map(&meta),
    })
    .unwrap();
    let schema = wire::json_schema(&meta, Channel::Iterate).to_string();
    let sid = w
        .add_schema("oclab.Iterate", "jsonschema", schema.as_bytes())
        .unwrap();
    let cid = w
        .add_channel(sid, "/iterates", "json", &BTreeMap::new())
        .unwrap();
    for i in 0..closed + open {
        if i == closed {
            w.flush().unwrap();
        }
        let data = wire::encode_message(&meta, &record(i, 6)).unwrap();
        let header = MessageHeader {
            channel_id: cid,
            sequence: i as u32,
            log_time: i * 1_000_000,
            publish_time: i * 1_000_000,
        };
        w.write_to_known_channel(&header, &data).unwrap();
    }
    w.into_inner().into_inner()
}

#[test]
fn a_killed_writer_leaves_a_readable_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("killed.mcap");
    for compression in [Some(Compression::Zstd), None] {
        let buf = killed_file(compression, 5, 3);
        // The open chunk's placeholder header (length u64::MAX) is in the file.
        let placeholder = [[0x06u8].as_slice(), &[0xff; 8]].concat();
        assert!(buf.windows(9).any(|w| w == placeholder));
        std::fs::write(&path, &buf).unwrap();
        let file = read_trajectories(&path).unwrap();
        assert!(!file.complete);
        assert_eq!(file.records.len(), 5, "{compression:?}");
        for (k, (c, r)) in file.records.iter().enumerate() {
            assert_eq!(*c, Channel::Iterate);
            assert!(same(r, &record(k as u64, 6)));
        }
    }

    // The real writer, dropped without running destructors as a kill would: everything up to
    // its last flushed chunk is on disk.
    let path = dir.path().join("forgotten.mcap");
    let mut w = TrajectoryWriter::create(&path, &meta()).unwrap();
    w.write(Channel::Demonstration, &record(0, 4)).unwrap();
    for i in 0..CHUNK_MAX_MESSAGES as u64 + 3 {
        w.write(Channel::Iterate, &record(i, 4)).unwrap();
    }
    std::mem::forget(w);
    let file = read_trajectories(&path).unwrap();
    assert!(!file.complete);
    assert_eq!(file.records.len(), 1 + CHUNK_MAX_MESSAGES);
}

#[test]
fn damaged_complete_files_error_and_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full.mcap");
    let recs = run_records(8, 6);
    write_file(&full, &recs);
    let buf = std::fs::read(&full).unwrap();
    let bad = dir.path().join("bad.mcap");
    let mut corrupt = 0;
    for pos in (0..buf.len()).step_by(5) {
        let mut b = buf.clone();
        b[pos] ^= 0x5a;
        std::fs::write(&bad, &b).unwrap();
        match read_trajectories(&bad) {
            // Only a damaged footer or end magic makes the file look cut off; then nothing is
            // lost.
            Ok(file) => {
                assert!(!file.complete, "flip at {pos} went unnoticed");
                assert!(pos >= buf.len() - 8 - 29, "flip at {pos} of {}", buf.len());
                assert_eq!(file.records.len(), recs.len());
                assert_prefix(&file.records, &recs);
            }
            Err(TrajLogError::Corrupt { .. }) => corrupt += 1,
            Err(TrajLogError::NotMcap { .. }) => assert!(pos < 8),
            Err(e) => panic!("flip at {pos}: unexpected {e}"),
        }
    }
    assert!(corrupt > 0);
}

#[test]
fn a_file_that_is_not_mcap_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notes.mcap");
    std::fs::write(
        &path,
        "# just some notes, long enough to look like a file\n",
    )
    .unwrap();
    let err = read_trajectories(&path).unwrap_err();
    assert!(matches!(err, TrajLogError::NotMcap { .. }), "{err}");
    assert!(err.to_string().contains("notes.mcap"), "{err}");

    // Empty: killed before the first flush.
    std::fs::write(&path, "").unwrap();
    let err = read_trajectories(&path).unwrap_err();
    assert!(matches!(err, TrajLogError::Incomplete { .. }), "{err}");
    assert!(err.to_string().contains("incomplete"), "{err}");

    let missing = dir.path().join("missing.mcap");
    let err = read_trajectories(&missing).unwrap_err();
    assert!(matches!(err, TrajLogError::Io { .. }), "{err}");
    assert!(err.to_string().contains("missing.mcap"), "{err}");
}

#[test]
fn an_mcap_file_without_oclab_metadata_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("other.mcap");
    let mut w = WriteOptions::new()
        .create(std::io::BufWriter::new(
            std::fs::File::create(&path).unwrap(),
        ))
        .unwrap();
    w.add_channel(0, "/chat", "json", &BTreeMap::new()).unwrap();
    w.finish().unwrap();
    drop(w);
    let err = read_trajectories(&path).unwrap_err();
    assert!(matches!(err, TrajLogError::MissingMetadata { .. }), "{err}");
}

#[test]
fn bad_metadata_and_records_are_refused_without_harm() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.mcap");
    let mut m = meta();
    m.states = vec!["q".into(), "q".into()];
    let err = TrajectoryWriter::create(&path, &m).unwrap_err();
    assert!(matches!(err, TrajLogError::InvalidMeta { .. }), "{err}");
    assert!(err.to_string().contains("appears twice"), "{err}");

    let mut w = TrajectoryWriter::create(&path, &meta()).unwrap();
    let mut r = record(0, 3);
    r.x[2].push(1.0);
    let err = w.write(Channel::Iterate, &r).unwrap_err();
    assert!(err.to_string().contains("x[2] has 3 values"), "{err}");
    let mut r = record(0, 3);
    r.t.pop();
    assert!(w.write(Channel::Iterate, &r).is_err());
    // The writer goes on, and the refused records left no trace.
    w.write(Channel::Iterate, &record(1, 3)).unwrap();
    w.finish().unwrap();
    let file = read_trajectories(&path).unwrap();
    assert_eq!(file.records.len(), 1);
    assert_eq!(file.records[0].1.index, 1);
}

#[test]
fn the_record_serde_form_reads_null_as_nan() {
    let mut r = record(2, 2);
    r.x[0][1] = f64::NAN;
    let text = serde_json::to_string(&r).unwrap();
    assert!(text.contains("null"), "{text}");
    let back: TrajectoryRecord = serde_json::from_str(&text).unwrap();
    assert!(same(&back, &r));
}

/// Writes a sample file for `.ci/check_mcap.py` when `OCLAB_TRAJLOG_SAMPLE` names a path.
#[test]
fn sample_file_for_the_python_check() {
    let Some(path) = std::env::var_os("OCLAB_TRAJLOG_SAMPLE") else {
        return;
    };
    write_file(Path::new(&path), &run_records(50, 20));
}
