//! Transport overhead: bytes per transition on the wire for the teacher and the student, and how
//! many batches per second the ingest server accepts over loopback with a no-op sink (training
//! off). `cargo run --release -p transport --example wire_cost [-- SECONDS]`.
//!
//! The student rows compare what the proto sends (one 32-float corner frame per step plus an
//! (H−1)-frame context per env and batch) with sending the H-frame window every step.

use std::time::{Duration, Instant};

use proto::fixtures::{CORNER_FRAME_DIM, labelled_student_batch, student_batch, teacher_batch};
use proto::v1::transition_service_client::TransitionServiceClient;
use proto::{BatchData, BatchLimits, Message, ObsMode, ValidatedBatch, v1};
use transport::ingest::{IngestConfig, IngestService, NoopSink};
use transport::{ClientConfig, GrpcServer, ServerConfig};

const H: usize = 32;
const E: usize = 64;

/// The same rollout with the H-frame window in `obs` at every step (what frames replace).
fn as_windows(mut b: BatchData) -> BatchData {
    b.obs_mode = ObsMode::State;
    b.obs_dim = H * CORNER_FRAME_DIM;
    b.obs = vec![0.25; b.samples() * b.obs_dim];
    b.history_len = 0;
    b.history_context.clear();
    b
}

fn wire(b: BatchData) -> v1::TransitionBatch {
    b.into()
}

fn bytes_per_transition(label: &str, b: BatchData) {
    let n = b.samples();
    let bytes = wire(b).encoded_len();
    println!("| {label} | {n} | {bytes} | {:.1} |", bytes as f64 / n as f64);
}

/// Decode + validate on one thread, no network: the server's per-batch CPU cost.
fn decode_validate(label: &str, b: BatchData, seconds: f64) {
    let bytes = wire(b).encode_to_vec();
    let limits = BatchLimits::default();
    let start = Instant::now();
    let mut batches = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        let m = v1::TransitionBatch::decode(bytes.as_slice()).unwrap();
        std::hint::black_box(ValidatedBatch::from_wire(m, &limits).unwrap());
        batches += 1;
    }
    let dt = start.elapsed().as_secs_f64();
    println!(
        "| {label} | {:.0} | {:.0} |",
        batches as f64 / dt,
        batches as f64 * bytes.len() as f64 / dt / 1e6
    );
}

/// `clients` streams of `msg` against a no-op sink for `seconds`; batches/s the server accepted.
async fn loopback(label: &str, msg: v1::TransitionBatch, clients: usize, seconds: f64) {
    let listener = transport::bind::bind("127.0.0.1:0".parse().unwrap(), None).await.unwrap();
    let uri = format!("http://{}", listener.local_addr().unwrap());
    let ingest = IngestService::new(NoopSink::default(), IngestConfig::default());
    let counters = ingest.counters();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = GrpcServer::new(ServerConfig::default(), None).add_service(ingest.into_server());
    let server = tokio::spawn(server.serve(listener, async move { drop(stopped.await) }));

    let bytes = msg.encoded_len() as f64;
    let samples = u64::from(msg.steps) * u64::from(msg.envs);
    let deadline = Instant::now() + Duration::from_secs_f64(seconds);
    let mut tasks = Vec::new();
    for actor in 0..clients {
        let (uri, mut msg) = (uri.clone(), msg.clone());
        msg.tag.as_mut().expect("fixtures are tagged").actor_id = actor as u64;
        tasks.push(tokio::spawn(async move {
            let ch = transport::client::connect(&uri, &ClientConfig::default(), None).await.unwrap();
            let mut client = TransitionServiceClient::new(ch).max_encoding_message_size(usize::MAX);
            // One stream per client; the generator stops at the deadline.
            let batches = repeat_until(msg, deadline);
            client.stream_transitions(batches).await.unwrap().into_inner().accepted_batches
        }));
    }
    let start = Instant::now();
    let mut accepted = 0;
    for t in tasks {
        accepted += t.await.unwrap();
    }
    let dt = start.elapsed().as_secs_f64();
    // Every batch sent must have been accepted, or the rate measures the wrong thing (a dropped
    // repeat costs far less than a real batch).
    let stats = counters.snapshot(0);
    assert!(stats.rejections.is_empty(), "batches were rejected: {:?}", stats.rejections);
    assert_eq!(accepted, stats.accepted_batches);
    let _ = stop.send(());
    server.await.unwrap().unwrap();
    let bps = accepted as f64 / dt;
    println!("| {label} | {clients} | {bps:.0} | {:.0} | {:.0} |", bps * samples as f64, bps * bytes / 1e6);
}

/// Yields copies of `msg` with increasing seqs (the ingest drops repeats) until `deadline`.
fn repeat_until(
    msg: v1::TransitionBatch,
    deadline: Instant,
) -> impl tokio_stream::Stream<Item = v1::TransitionBatch> + Send + 'static {
    let batches = (0u64..).map(move |seq| {
        let mut m = msg.clone();
        m.tag.as_mut().expect("fixtures are tagged").seq = seq;
        m
    });
    tokio_stream::iter(batches.take_while(move |_| Instant::now() < deadline))
}

fn main() {
    let seconds: f64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(3.0);

    println!("## Bytes per transition (E {E}, H {H}, protobuf encoded)\n");
    println!("| batch | samples | bytes | bytes/transition |\n| --- | --- | --- | --- |");
    for t in [32, 128] {
        bytes_per_transition(&format!("teacher, 34-d state, T {t}"), teacher_batch(t, E, 1));
        bytes_per_transition(&format!("student RL, frames + 34-d critic, T {t}"), student_batch(t, E, H, 1));
        bytes_per_transition(
            &format!("student RL, H-frame windows + critic, T {t}"),
            as_windows(student_batch(t, E, H, 1)),
        );
        bytes_per_transition(
            &format!("student IL, frames + labels, T {t}"),
            labelled_student_batch(t, E, H, 1),
        );
    }

    println!("\n## Server CPU per batch: decode + validate, one thread, no network\n");
    println!("| batch (T 32 × E 64) | batches/s | MB/s |\n| --- | --- | --- |");
    decode_validate("teacher", teacher_batch(32, E, 2), seconds);
    decode_validate("student RL frames", student_batch(32, E, H, 2), seconds);

    println!("\n## Ingest over loopback gRPC, no-op sink (client encode + server decode/validate)\n");
    println!(
        "| batch (T 32 × E 64) | clients | batches/s | samples/s | MB/s |\n| --- | --- | --- | --- | --- |"
    );
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        for clients in [1, 2] {
            loopback("teacher", wire(teacher_batch(32, E, 3)), clients, seconds).await;
            loopback("student RL frames", wire(student_batch(32, E, H, 3)), clients, seconds).await;
        }
        loopback("small teacher (T 4 × E 16)", wire(teacher_batch(4, 16, 3)), 2, seconds).await;
    });
}
