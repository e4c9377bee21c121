//! Faults against the real processes on loopback: bad batches sent to a running learner with a
//! raw gRPC client are INVALID_ARGUMENT, counted by reason in `GetIngestStats` and in `bootfly
//! status`, and never trained on or counted (the run still ends at its exact budget); an actor
//! frozen with SIGSTOP mid-run does not wedge the learner: keepalive closes its connection,
//! a silent stream is ended by the idle timeout, the coordinator reaps its lease, and the other
//! actor finishes the budget. Everything waits by polling with deadlines.

mod support;

use std::path::{Path, PathBuf};
use std::time::Duration;

use proto::v1::transition_service_client::TransitionServiceClient;
use proto::v1::{self, GetIngestStatsRequest, IngestStats, TransitionBatch};
use support::{
    Kill, Stopped, TCP_ESTABLISHED, accepted_in, log_of, poll, port_of, spawn, start_coordinator,
    start_learner, status_text, tcp_sockets, teacher_run_config, temp_dir, wait_exit,
};
use tonic::Code;
use transport::{AuthChannel, ClientConfig};

/// 16 envs × 32 steps per update; actors bring 8 envs each. `learner` goes into `[learner]`.
fn config(dir: &Path, total_steps: u64, learner: &str) -> PathBuf {
    teacher_run_config(dir, total_steps, 0, learner)
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap()
}

async fn client(addr: &str) -> TransitionServiceClient<AuthChannel> {
    let ch = transport::client::connect(&format!("http://{}", addr.trim()), &ClientConfig::default(), None)
        .await
        .unwrap();
    TransitionServiceClient::new(ch)
}

/// A well-formed Phase I batch (T 32, E `envs`) from an actor id the coordinator never hands out,
/// so its seqs cannot collide with a real actor's.
fn teacher_batch(envs: usize, seq: u64) -> TransitionBatch {
    let mut b = proto::fixtures::teacher_batch(32, envs, seq);
    (b.tag.actor_id, b.tag.assignment_id, b.tag.seq) = (9_999, 9_999, seq);
    b.into()
}

/// Sends `batch` alone on a stream; the learner's answer.
async fn send(c: &mut TransitionServiceClient<AuthChannel>, batch: TransitionBatch) -> tonic::Status {
    match c.stream_transitions(tokio_stream::iter([batch])).await {
        Ok(r) => panic!("accepted: {:?}", r.into_inner()),
        Err(s) => s,
    }
}

/// Sends `bytes` as the body of one StreamTransitions message, bypassing protobuf encoding.
async fn send_raw(addr: &str, bytes: Vec<u8>) -> tonic::Status {
    let ch = transport::client::connect(&format!("http://{}", addr.trim()), &ClientConfig::default(), None)
        .await
        .unwrap();
    let mut grpc = tonic::client::Grpc::new(ch);
    grpc.ready().await.unwrap();
    let path = tonic::codegen::http::uri::PathAndQuery::from_static(
        "/bootfly.v1.TransitionService/StreamTransitions",
    );
    let req = tonic::Request::new(tokio_stream::iter([bytes]));
    match grpc.client_streaming::<_, Vec<u8>, Vec<u8>, _>(req, path, RawCodec).await {
        Ok(_) => panic!("the learner took bytes that are no TransitionBatch"),
        Err(s) => s,
    }
}

/// A codec passing bytes through as they are.
#[derive(Clone, Copy)]
struct RawCodec;

impl tonic::codec::Codec for RawCodec {
    type Encode = Vec<u8>;
    type Decode = Vec<u8>;
    type Encoder = RawCodec;
    type Decoder = RawCodec;
    fn encoder(&mut self) -> RawCodec {
        RawCodec
    }
    fn decoder(&mut self) -> RawCodec {
        RawCodec
    }
}

impl tonic::codec::Encoder for RawCodec {
    type Item = Vec<u8>;
    type Error = tonic::Status;
    fn encode(&mut self, item: Vec<u8>, dst: &mut tonic::codec::EncodeBuf<'_>) -> Result<(), tonic::Status> {
        use prost::bytes::BufMut;
        dst.put_slice(&item);
        Ok(())
    }
}

impl tonic::codec::Decoder for RawCodec {
    type Item = Vec<u8>;
    type Error = tonic::Status;
    fn decode(&mut self, src: &mut tonic::codec::DecodeBuf<'_>) -> Result<Option<Vec<u8>>, tonic::Status> {
        use prost::bytes::Buf;
        let mut out = vec![0; src.remaining()];
        src.copy_to_slice(&mut out);
        Ok(Some(out))
    }
}

/// Batches rejected for `reason` so far.
fn rejected(s: &IngestStats, reason: v1::RejectReason) -> u64 {
    s.rejections.iter().filter(|r| r.reason() == reason).map(|r| r.batches).sum()
}

#[test]
fn bad_batches_are_invalid_argument_counted_by_reason_and_never_trained_on() {
    let dir = temp_dir("faults-bad-batches");
    let budget = 16 * 32 * 24;
    let cfg = config(&dir, budget, "");
    let (learner, laddr) = start_learner(&dir, &cfg, "127.0.0.1:0");
    let mut kids = Kill(vec![learner]);
    let (mut coord, caddr) = start_coordinator(&dir, &cfg, &laddr);
    let rt = runtime();
    let mut c = rt.block_on(client(&laddr));

    // (what, batch, reason in the status message); one stream each: a bad batch ends its call.
    let mut nan_reward = teacher_batch(8, 1);
    nan_reward.rewards[5] = f32::NAN;
    let mut nan_obs = teacher_batch(8, 2);
    nan_obs.obs[40] = f32::NAN;
    let mut short_obs = teacher_batch(8, 3);
    short_obs.obs.pop();
    // Valid on the wire, but 33-wide observations are not what this learner trains.
    let mut wrong_dim = proto::fixtures::teacher_batch(32, 8, 4);
    let (n, k, e) = (32 * 8, wrong_dim.final_index.len(), 8);
    wrong_dim.obs_dim = 33;
    wrong_dim.obs = vec![0.5; n * 33];
    wrong_dim.final_critic_obs = vec![0.5; k * 33];
    wrong_dim.last_critic_obs = vec![0.5; e * 33];
    (wrong_dim.tag.actor_id, wrong_dim.tag.assignment_id, wrong_dim.tag.seq) = (9_999, 9_999, 4);
    // proto::BatchLimits::default(): 65 536 samples, 32 MiB. The first is found from the header,
    // the second from the length prefix, before its body is read.
    let too_many_samples = teacher_batch(2_049, 5);
    let too_many_bytes = teacher_batch(8_200, 6);
    let cases = [
        ("NaN reward", nan_reward, "non_finite"),
        ("NaN obs", nan_obs, "non_finite"),
        ("short obs", short_obs, "shape"),
        ("33-wide obs", wrong_dim.into(), "refused by the learner"),
        ("65 568 samples", too_many_samples, "too_large"),
        ("≈ 42 MB", too_many_bytes, "too_large"),
    ];
    for (what, batch, reason) in cases {
        let s = rt.block_on(send(&mut c, batch));
        assert_eq!(s.code(), Code::InvalidArgument, "{what}: {}", s.message());
        assert!(s.message().contains(reason), "{what}: {}", s.message());
    }

    // Bytes that are no protobuf at all (a truncated varint) are bad input too, not a broken stream.
    let s = rt.block_on(send_raw(&laddr, vec![0x08, 0xff]));
    assert_eq!(s.code(), Code::InvalidArgument, "undecodable bytes: {}", s.message());
    assert!(s.message().contains("invalid_field"), "{}", s.message());

    let stats = rt.block_on(c.get_ingest_stats(GetIngestStatsRequest {})).unwrap().into_inner();
    let by_reason = [
        (v1::RejectReason::NonFinite, 2),
        (v1::RejectReason::Shape, 1),
        (v1::RejectReason::Sink, 1),
        (v1::RejectReason::TooLarge, 2),
        (v1::RejectReason::InvalidField, 1),
    ];
    for (reason, n) in by_reason {
        assert_eq!(rejected(&stats, reason), n, "{reason:?}: {stats:?}");
    }
    assert_eq!((stats.accepted_batches, stats.accepted_samples), (0, 0), "{stats:?}");
    let too_large = stats.rejections.iter().find(|r| r.reason() == v1::RejectReason::TooLarge).unwrap();
    assert_eq!(too_large.samples, 32 * 2_049, "claimed samples; the undecoded batch claims none");

    // The coordinator polls the same counters into its status.
    let text = poll(Duration::from_secs(30), "rejections in `bootfly status`", || {
        status_text(&caddr).filter(|s| {
            s.contains("not trained on: [Shape 1, NonFinite 2, TooLarge 2, InvalidField 1, Sink 1]")
        })
    });
    assert!(text.contains("ingest: 0 batches accepted"), "{text}");

    // A real actor trains the run to its exact budget; a bad batch in the middle changes nothing.
    kids.0.push(spawn(&["actor", "--coordinator", &caddr], &dir.join("actor.log")));
    let mid = poll(Duration::from_secs(60), "training under way", || {
        accepted_in(&dir.join("learner")).filter(|&a| a > 0)
    });
    assert!(mid < budget, "the run finished before the mid-run batch could be sent ({mid})");
    let mut late = teacher_batch(8, 7);
    late.actions[0] = f32::INFINITY;
    let s = rt.block_on(send(&mut c, late));
    assert_eq!(s.code(), Code::InvalidArgument, "{}", s.message());
    let stats = rt.block_on(c.get_ingest_stats(GetIngestStatsRequest {})).unwrap().into_inner();
    assert_eq!(rejected(&stats, v1::RejectReason::NonFinite), 3, "{stats:?}");

    let status = wait_exit(&mut coord, Duration::from_secs(120), "the coordinator to finish");
    let log = log_of(&dir.join("coordinator.log"));
    assert!(status.success(), "{log}");
    assert!(log.contains(&format!("run finished: {budget}/{budget} samples")), "{log}");
    assert_eq!(accepted_in(&dir.join("learner")), Some(budget));
    // The coordinator stops the learner at the end; it reports what it trained on as it exits.
    let learner_exit = wait_exit(&mut kids.0[0], Duration::from_secs(60), "the learner to stop");
    let llog = log_of(&dir.join("learner.log"));
    assert!(learner_exit.success(), "{llog}");
    assert!(llog.contains(&format!("plan done: {budget} samples accepted in the last phase")), "{llog}");
}

#[test]
fn a_frozen_actor_is_cut_off_and_reaped_and_the_other_one_finishes_the_budget() {
    let dir = temp_dir("faults-sigstop");
    let budget = 16 * 32 * 128;
    // Short enough to see within the run, long enough that a loaded box answering a PING or
    // sending a batch late does not cut the healthy peers.
    let timeouts = "idle_timeout_s = 2.0\nkeepalive_interval_s = 1.0\nkeepalive_timeout_s = 2.0";
    let cfg = config(&dir, budget, timeouts);
    let (learner, laddr) = start_learner(&dir, &cfg, "127.0.0.1:0");
    let mut kids = Kill(vec![learner]);
    let (mut coord, caddr) = start_coordinator(&dir, &cfg, &laddr);
    let frozen = spawn(&["actor", "--coordinator", &caddr, "--name", "frozen"], &dir.join("frozen.log"));
    kids.0.push(spawn(&["actor", "--coordinator", &caddr, "--name", "healthy"], &dir.join("healthy.log")));
    poll(Duration::from_secs(60), "both actors in `bootfly status`", || {
        status_text(&caddr).filter(|s| s.contains(" frozen[") && s.contains(" healthy["))
    });
    poll(Duration::from_secs(60), "training under way", || {
        accepted_in(&dir.join("learner")).filter(|&a| a > 0)
    });

    // A stream that is open but silent (its client alive, so keepalive is answered).
    let rt = runtime();
    let mut silent = rt.block_on(client(&laddr));
    let call =
        rt.spawn(async move { silent.stream_transitions(tokio_stream::pending::<TransitionBatch>()).await });

    let at_stop = accepted_in(&dir.join("learner")).unwrap_or(0);
    let stopped_at = std::time::Instant::now();
    let frozen = Stopped::stop(frozen);
    let (pid, lport) = (frozen.0.id(), port_of(&laddr));
    let peer_ports: Vec<u16> = tcp_sockets(pid)
        .into_iter()
        .filter(|s| s.1 == lport && s.2 == TCP_ESTABLISHED)
        .map(|s| s.0)
        .collect();
    assert!(!peer_ports.is_empty(), "the frozen actor had no connection to the learner");
    let learner_pid = kids.0[0].id();

    // Its kernel still acknowledges TCP, but nobody answers HTTP/2 PINGs: the learner drops the
    // connection, which ends its policy watch and any transition stream on it. Seen from the
    // learner's side: its FIN can sit behind policy bytes that the stopped actor's full receive
    // window will never take, so the actor's end may stay ESTABLISHED for minutes.
    poll(Duration::from_secs(60), "the learner to close the frozen actor's connection", || {
        let held = tcp_sockets(learner_pid).into_iter().any(|s| s.0 == lport && peer_ports.contains(&s.1));
        (!held).then_some(())
    });
    let at_close = accepted_in(&dir.join("learner")).unwrap();
    eprintln!(
        "frozen at {at_stop}/{budget} samples; its connection closed {:.1} s later, at {at_close}",
        stopped_at.elapsed().as_secs_f64()
    );
    assert!(at_close < budget, "the run ended first, so the learner's exit closed it ({at_close})");

    let err = rt.block_on(call).unwrap().unwrap_err();
    assert_eq!(err.code(), Code::DeadlineExceeded, "{}", err.message());
    assert!(err.message().contains("no batch for"), "{}", err.message());
    let mut c = rt.block_on(client(&laddr));
    let stats = rt.block_on(c.get_ingest_stats(GetIngestStatsRequest {})).unwrap().into_inner();
    let streams = stats.streams.unwrap();
    eprintln!("learner's transition streams so far: {streams:?}");
    assert!(streams.idle_timeout >= 1, "{streams:?}");

    poll(Duration::from_secs(30), "the frozen actor's lease to be reaped", || {
        status_text(&caddr).filter(|s| !s.contains(" frozen[") && s.contains(" healthy["))
    });

    let status = wait_exit(&mut coord, Duration::from_secs(180), "the coordinator to finish");
    let log = log_of(&dir.join("coordinator.log"));
    assert!(status.success(), "{log}");
    assert!(log.contains(&format!("run finished: {budget}/{budget} samples")), "{log}");
    let dead: u64 = log
        .split(" dead actors")
        .next()
        .and_then(|s| s.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no dead-actor count in {log}"));
    assert!(dead >= 1, "{log}");
    assert_eq!(accepted_in(&dir.join("learner")), Some(budget));
    drop(frozen); // SIGCONT, then SIGKILL
}
