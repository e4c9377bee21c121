# The run config, read by the learner and the coordinator as `--config /etc/bootfly/run.toml`.
# The same content as configs/quick.toml (a run config holds no addresses: those are flags in
# learner.yaml, coordinator.yaml and actors.yaml). tests/deploy_manifests.rs parses it with the
# loader `bootfly learner`/`coordinator` use and fails when it drifts from configs/quick.toml.
apiVersion: v1
kind: ConfigMap
metadata:
  name: bootfly-run-config
  labels:
    app.kubernetes.io/name: bootfly
data:
  run.toml: |
    # configs/quick.toml: a short teacher run (Phase I, PPO). The learner meets
    # `teacher.total_steps` exactly (a multiple of `teacher.num_envs`). Sized for the 2 actor
    # replicas of actors.yaml; more actors each bring `service.actor_envs` envs.

    [plan]
    name = "quick"
    # Evaluate the current policy every this many accepted samples, and at the end of the phase.
    eval_every_samples = 65536

    [service]
    # E per actor: 2 actors × 32 envs fill one 64-env PPO batch.
    actor_envs = 32
    heartbeat_interval_ms = 500
    lease_ms = 3000
    poll_ms = 200

    [learner]
    max_policy_lag = 1
    checkpoint_every = 4
    queue_batches = 4

    [teacher]
    num_envs = 64
    rollout_steps = 64
    total_steps = 262144
    seed = 1

    [teacher.ppo]
    epochs = 4
    minibatches = 4

    [teacher.env]
    track = "splits"

    [teacher.eval]
    trials = 8
    max_laps = 1
    max_steps = 1200
