# syntax=docker/dockerfile:1
# The bootfly image: one binary, every role (learner, coordinator, actor, status, train, ...).
#
#   docker build -f deploy/Dockerfile -t bootfly:0.1.0 .      (from the repository root)
#
# Build stage: the official Rust image, the workspace's rust-version. Everything the build needs is
# a Cargo dependency (protoc is vendored by a crate; the zstd/lz4 C sources are compiled with the
# image's gcc), so nothing is installed from the system. Debian trixie on both sides, so the
# binary finds the glibc it was linked against.
FROM rust:1.95-trixie AS builder
WORKDIR /src
COPY . .
# Debug info stripped (symbols kept, so backtraces still name functions): ~23 MB instead of ~160 MB.
ENV CARGO_PROFILE_RELEASE_STRIP=debuginfo
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked -p bootfly \
    && install -D -m 0755 target/release/bootfly /out/bootfly

# Runtime: the binary and configs/ on slim Debian, as a non-root user (uid/gid 10001, which the
# Kubernetes manifests in deploy/k8s run as). Relative paths resolve in /app, as in the repository:
# `--config configs/quick.toml`, run directories under /app/runs (mount a volume there).
FROM debian:trixie-slim
RUN groupadd --system --gid 10001 bootfly \
    && useradd --system --uid 10001 --gid bootfly --home-dir /app --no-create-home \
        --shell /usr/sbin/nologin bootfly \
    && mkdir -p /app/runs \
    && chown bootfly:bootfly /app/runs
COPY --from=builder /out/bootfly /usr/local/bin/bootfly
COPY configs/ /app/configs/
WORKDIR /app
USER 10001:10001
# The services stop cleanly (learner checkpoint kept, run.mcap finished, actors deregistered) on
# SIGINT, the one signal they handle. SIGTERM has no handler: as PID 1 it would be ignored until
# the runtime's SIGKILL at the end of the grace period. `docker stop` and Kubernetes (containerd,
# CRI-O) send the image's STOPSIGNAL.
STOPSIGNAL SIGINT
# coordinator, learner (their --listen defaults; in a container pass --listen 0.0.0.0:PORT and a token)
EXPOSE 50051 50052
ENTRYPOINT ["bootfly"]
CMD ["--help"]
