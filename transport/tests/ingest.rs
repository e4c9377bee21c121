//! The transition-ingest service over real gRPC on loopback: what reaches the sink, what is
//! rejected and how it is counted, and what happens to streams that stall or lose their peer.

mod common;

use std::net::SocketAddr;
use std::time::Duration;

use common::{TestServer, batch, eventually, within};
use proto::v1::transition_service_client::TransitionServiceClient;
use proto::{RejectReason, v1};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::watch;
use tokio_stream::wrappers::ReceiverStream;
use tonic::Code;
use transport::ingest::{ACCEPTED_BATCHES_KEY, IngestConfig, NOT_COLLECTING_KEY, StreamEnd};
use transport::{ClientConfig, ServerConfig};

const T: Duration = Duration::from_secs(10);

fn rejected(s: &TestServer, r: RejectReason) -> u64 {
    s.ingest.counters().rejected_batches(r)
}

#[tokio::test]
async fn good_batches_are_accepted_and_reach_the_sink_in_order() {
    let mut s = TestServer::default().await;
    let mut client = s.client().await;
    let sent: Vec<_> = (0..3).map(|seq| batch(seq, 0)).collect();
    let summary = client.stream_transitions(tokio_stream::iter(sent.clone())).await.unwrap().into_inner();
    assert_eq!((summary.accepted_batches, summary.accepted_samples, summary.stale_batches), (3, 192, 0));
    for want in sent {
        let got = within(T, "batch in the sink", s.batches.recv()).await.unwrap();
        assert_eq!(v1::TransitionBatch::from(got.into_data()), want);
    }
    let stats = client.get_ingest_stats(v1::GetIngestStatsRequest {}).await.unwrap().into_inner();
    assert_eq!((stats.accepted_batches, stats.accepted_samples), (3, 192));
    assert!(stats.rejections.is_empty());
    assert_eq!(stats.streams.unwrap().completed, 1);
}

#[tokio::test]
async fn a_nan_batch_is_invalid_argument_counted_and_never_reaches_the_sink() {
    let mut s = TestServer::default().await;
    let mut client = s.client().await;
    let mut bad = batch(1, 0);
    bad.rewards[7] = f32::NAN;
    let err =
        client.stream_transitions(tokio_stream::iter([batch(0, 0), bad, batch(2, 0)])).await.unwrap_err();
    assert_eq!(err.code(), Code::InvalidArgument);
    assert!(err.message().contains("seq 1") && err.message().contains("non_finite"), "{}", err.message());
    assert!(err.message().contains("`rewards`[7] is NaN (step 1, env 3)"), "{}", err.message());
    assert_eq!(err.metadata().get(ACCEPTED_BATCHES_KEY).unwrap(), "1");
    assert_eq!(rejected(&s, RejectReason::NonFinite), 1);
    // Only the batch before the bad one was accepted; the one after was never read.
    assert_eq!(within(T, "first batch", s.batches.recv()).await.unwrap().tag.seq, 0);
    assert!(s.batches.try_recv().is_err());
    // The server, and even the same connection, go on serving.
    let ok = client.stream_transitions(tokio_stream::iter([batch(3, 0)])).await.unwrap().into_inner();
    assert_eq!(ok.accepted_batches, 1);
    let streams = s.ingest.stats().streams.unwrap();
    assert_eq!((streams.rejected, streams.completed), (1, 1));
}

/// A sink that stops collecting answers UNAVAILABLE marked `bootfly-not-collecting` (actors hold
/// their next rollout on it), which a transport failure never carries; the batch counts as a sink
/// rejection, not as accepted.
#[tokio::test]
async fn a_closed_sink_is_unavailable_and_marked_not_collecting() {
    let mut s = TestServer::default().await;
    let mut client = s.client().await;
    // Dropping the receiver closes the sink's channel: the learner has stopped taking batches.
    drop(std::mem::replace(&mut s.batches, tokio::sync::mpsc::channel(1).1));
    let err = client.stream_transitions(tokio_stream::iter([batch(0, 0)])).await.unwrap_err();
    assert_eq!(err.code(), Code::Unavailable, "{}", err.message());
    assert_eq!(err.metadata().get(NOT_COLLECTING_KEY).unwrap(), "1");
    assert_eq!(rejected(&s, RejectReason::Sink), 1);
    assert_eq!(s.ingest.stats().accepted_batches, 0);

    // An unreachable learner is UNAVAILABLE too, but from the transport: no marker.
    let addr = s.addr;
    drop(client);
    s.stop().await.unwrap();
    let channel =
        transport::client::connect_lazy(&format!("http://{addr}"), &ClientConfig::default(), None).unwrap();
    let err = TransitionServiceClient::new(channel)
        .stream_transitions(tokio_stream::iter([batch(1, 0)]))
        .await
        .unwrap_err();
    assert_eq!(err.code(), Code::Unavailable, "{}", err.message());
    assert!(err.metadata().get(NOT_COLLECTING_KEY).is_none());
}

#[tokio::test]
async fn a_wrong_shape_batch_is_invalid_argument_and_counted() {
    let s = TestServer::default().await;
    let mut client = s.client().await;
    let mut bad = batch(0, 0);
    bad.obs.truncate(100);
    let err = client.stream_transitions(tokio_stream::iter([bad])).await.unwrap_err();
    assert_eq!(err.code(), Code::InvalidArgument);
    assert!(err.message().contains("`obs` has 100 values, expected 2176"), "{}", err.message());
    assert_eq!(rejected(&s, RejectReason::Shape), 1);
    let stats = s.ingest.stats();
    assert_eq!(stats.rejections[0].reason(), v1::RejectReason::Shape);
    assert_eq!(stats.rejections[0].samples, 64);
}

#[tokio::test]
async fn oversized_batches_are_invalid_argument_and_counted() {
    let limits = proto::BatchLimits { max_samples: 32, max_bytes: 64 << 10, ..Default::default() };
    let cfg = IngestConfig { limits, ..Default::default() };
    let s = TestServer::start(ServerConfig::default(), cfg, None).await;
    let mut client = s.client().await;

    // 64 samples > 32: found from the header.
    let err = client.stream_transitions(tokio_stream::iter([batch(0, 0)])).await.unwrap_err();
    assert_eq!(err.code(), Code::InvalidArgument);
    assert!(err.message().contains("64 samples"), "{}", err.message());

    // ≈ 300 kB > 64 KiB: refused by the decoder from the length prefix, still INVALID_ARGUMENT.
    let mut big = batch(1, 0);
    big.obs.resize(75_000, 0.5);
    let err = client.stream_transitions(tokio_stream::iter([big])).await.unwrap_err();
    assert_eq!(err.code(), Code::InvalidArgument, "{}", err.message());
    assert!(err.message().contains("too large"), "{}", err.message());

    assert_eq!(rejected(&s, RejectReason::TooLarge), 2);
}

#[tokio::test]
async fn stale_batches_are_dropped_and_counted_and_the_stream_goes_on() {
    let mut s = TestServer::default().await; // max_policy_lag 1
    s.version.set(5);
    let mut client = s.client().await;
    let summary = client
        .stream_transitions(tokio_stream::iter([batch(0, 5), batch(1, 3), batch(2, 4)]))
        .await
        .unwrap()
        .into_inner();
    assert_eq!((summary.accepted_batches, summary.stale_batches, summary.stale_samples), (2, 1, 64));
    assert_eq!(summary.policy_version, 5);
    let seqs = [s.batches.recv().await.unwrap().tag.seq, s.batches.recv().await.unwrap().tag.seq];
    assert_eq!(seqs, [0, 2]);
    assert_eq!(rejected(&s, RejectReason::Stale), 1);
    let diff = s.ingest.stats().version_diff.unwrap();
    assert_eq!((diff.count, diff.max), (3, 2));
    assert_eq!(&diff.histogram[..3], &[1, 1, 1]);
    assert!((diff.mean - 1.0).abs() < 1e-12);

    // A version the learner has not published ends the stream: the actor must refetch.
    let err = client.stream_transitions(tokio_stream::iter([batch(3, 6)])).await.unwrap_err();
    assert_eq!(err.code(), Code::FailedPrecondition);
    assert_eq!(rejected(&s, RejectReason::FutureVersion), 1);
}

#[tokio::test]
async fn a_repeated_seq_is_dropped_so_nothing_is_counted_twice() {
    let mut s = TestServer::default().await;
    let mut client = s.client().await;
    let sent = [batch(0, 0), batch(1, 0), batch(1, 0), batch(0, 0), batch(2, 0)];
    let summary = client.stream_transitions(tokio_stream::iter(sent)).await.unwrap().into_inner();
    assert_eq!((summary.accepted_batches, summary.duplicate_batches), (3, 2));
    // A retry on a new stream (an actor that reconnected) is caught too.
    let again = client.stream_transitions(tokio_stream::iter([batch(2, 0)])).await.unwrap().into_inner();
    assert_eq!((again.accepted_batches, again.duplicate_batches), (0, 1));
    assert_eq!(rejected(&s, RejectReason::Duplicate), 3);
    assert_eq!(s.ingest.counters().accepted_samples(), 3 * 64);
    let seqs: Vec<u64> = (0..3).map(|_| s.batches.try_recv().unwrap().tag.seq).collect();
    assert_eq!(seqs, [0, 1, 2]);
}

#[tokio::test]
async fn a_client_that_stops_sending_is_timed_out_and_others_are_still_served() {
    let cfg = IngestConfig { idle_timeout: Duration::from_millis(300), ..Default::default() };
    let mut s = TestServer::start(ServerConfig::default(), cfg, None).await;
    let mut stalled = s.client().await;
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    tx.send(batch(0, 0)).await.unwrap();
    let call = tokio::spawn(async move { stalled.stream_transitions(ReceiverStream::new(rx)).await });
    // `tx` stays alive: the stream is open but silent.
    within(T, "stalled client's first batch", s.batches.recv()).await.unwrap();

    // Another actor is served while the first one hangs.
    let mut other = s.client().await;
    let ok = other.stream_transitions(tokio_stream::iter([batch(1, 0)])).await.unwrap().into_inner();
    assert_eq!(ok.accepted_batches, 1);

    let err = within(T, "idle timeout", call).await.unwrap().unwrap_err();
    assert_eq!(err.code(), Code::DeadlineExceeded, "{}", err.message());
    assert_eq!(err.metadata().get(ACCEPTED_BATCHES_KEY).unwrap(), "1");
    let c = s.ingest.counters();
    assert_eq!((c.streams_ended(StreamEnd::IdleTimeout), c.active_streams()), (1, 0));
    drop(tx);
}

/// A TCP relay that can go silent: after `freeze` it forwards nothing in either direction but
/// keeps both sockets open, like a peer behind a dead link (no FIN, no RST ever arrives).
async fn freezable_relay(upstream: SocketAddr) -> (SocketAddr, watch::Sender<bool>) {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (freeze, frozen) = watch::channel(false);
    tokio::spawn(async move {
        let (client, _) = listener.accept().await.unwrap();
        let server = TcpStream::connect(upstream).await.unwrap();
        let ((cr, cw), (sr, sw)) = (client.into_split(), server.into_split());
        tokio::spawn(pump(cr, sw, frozen.clone()));
        tokio::spawn(pump(sr, cw, frozen));
    });
    (addr, freeze)
}

async fn pump(mut from: OwnedReadHalf, mut to: OwnedWriteHalf, mut frozen: watch::Receiver<bool>) {
    let mut buf = vec![0u8; 64 << 10];
    loop {
        tokio::select! {
            biased;
            // The guard `wait_for` returns is dropped inside, so the future stays `Send`.
            () = async { drop(frozen.wait_for(|f| *f).await) } => break,
            n = from.read(&mut buf) => match n {
                Ok(0) | Err(_) => return, // a real close is passed on (dropping `to` sends FIN)
                Ok(n) => if to.write_all(&buf[..n]).await.is_err() { return },
            },
        }
    }
    // Frozen: hold both halves open and silent until the test's runtime ends.
    std::future::pending::<()>().await;
    drop((from, to));
}

#[tokio::test]
async fn a_peer_that_goes_silent_mid_stream_is_dropped_by_keepalive_and_others_are_served() {
    let server_cfg = ServerConfig {
        // Short enough to finish quickly, with enough slack that a busy CI box answering a PING
        // late does not cut the healthy connections of this test.
        keepalive_interval: Duration::from_millis(250),
        keepalive_timeout: Duration::from_secs(1),
        ..ServerConfig::default()
    };
    // The idle timeout is far away, so only keepalive can end the stream in time.
    let ingest = IngestConfig { idle_timeout: Duration::from_secs(120), ..IngestConfig::default() };
    let mut s = TestServer::start(server_cfg, ingest, None).await;
    let (relay, freeze) = freezable_relay(s.addr).await;
    let channel =
        transport::client::connect(&format!("http://{relay}"), &ClientConfig::default(), None).await.unwrap();
    let mut client = TransitionServiceClient::new(channel);
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    tx.send(batch(0, 0)).await.unwrap();
    let call = tokio::spawn(async move { client.stream_transitions(ReceiverStream::new(rx)).await });
    within(T, "first batch through the relay", s.batches.recv()).await.unwrap();
    let c = s.ingest.counters();
    assert_eq!(c.active_streams(), 1);

    freeze.send(true).unwrap();
    eventually(T, "the server drops the silent peer's stream", || c.active_streams() == 0).await;
    assert_eq!(c.streams_ended(StreamEnd::Broken), 1);
    assert_eq!(c.streams_ended(StreamEnd::IdleTimeout), 0);
    assert_eq!(c.streams_ended(StreamEnd::Completed), 0);

    let ok = s.client().await.stream_transitions(tokio_stream::iter([batch(1, 0)])).await.unwrap();
    assert_eq!(ok.into_inner().accepted_batches, 1);
    call.abort();
    drop(tx);
}
