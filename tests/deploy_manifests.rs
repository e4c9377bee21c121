//! `deploy/` stays true to the binary it deploys. Every YAML document in deploy/k8s is parsed and
//! checked against the real `bootfly`: containers run real subcommands with flags that the
//! subcommand's `--help` lists (required ones included); listen ports, container ports, probe ports
//! and the Services' targetPorts agree; the coordinator points at the learner Service and the actors
//! at the coordinator Service; the ConfigMap's run config loads with `RunConfig::from_toml` (what
//! `bootfly learner`/`coordinator`/`train` load it with), uses only real keys and is
//! configs/quick.toml; token, Secret, ConfigMap and PVC references resolve; a non-loopback listener
//! has a token (the bind policy). The Dockerfile builds the root package with the workspace's Rust
//! and copies paths that exist and .dockerignore keeps. deploy/local.sh passes `bash -n`, calls
//! only real flags, runs a tiny run to the end and stops every process it started on SIGINT.

mod support;

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use serde::Deserialize;
use serde_yaml::Value;
use support::temp_dir;

const BIN: &str = env!("CARGO_BIN_EXE_bootfly");
const ROOT: &str = env!("CARGO_MANIFEST_DIR");
const TOKEN_VAR: &str = "BOOTFLY_TOKEN";

fn root() -> &'static Path {
    Path::new(ROOT)
}

fn read(rel: &str) -> String {
    std::fs::read_to_string(root().join(rel)).unwrap_or_else(|e| panic!("reading {rel}: {e}"))
}

// ---------------------------------------------------------------------------------------------
// The binary's real interface, from `--help`.

#[derive(Clone, Debug)]
struct Help {
    text: String,
    /// `--flag` → whether it takes a value (`--flag <VALUE>`).
    flags: BTreeMap<String, bool>,
    /// Flags in the `Usage:` line outside `[...]`: clap's required options.
    required: Vec<String>,
}

/// `bootfly <sub> --help`, parsed (memoised: the tests ask for the same few subcommands).
fn help(sub: &str) -> Help {
    static CACHE: OnceLock<Mutex<HashMap<String, Help>>> = OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    if let Some(h) = cache.lock().unwrap().get(sub) {
        return h.clone();
    }
    let out = Command::new(BIN).args([sub, "--help"]).output().expect("run bootfly --help");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "`bootfly {sub} --help` failed: `{sub}` is not a bootfly subcommand\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Option lines start with their spec: `  -h, --help` or `      --config <CONFIG>  what it is`.
    let mut flags = BTreeMap::new();
    for line in text.lines().filter(|l| l.starts_with(' ')) {
        let words: Vec<&str> = line.split_whitespace().collect();
        for (i, w) in words.iter().enumerate().take_while(|(_, w)| w.starts_with('-') || w.starts_with('<')) {
            let w = w.trim_end_matches(',');
            if w.starts_with("--") && w.len() > 2 {
                let takes = words.get(i + 1).is_some_and(|n| n.starts_with('<'));
                flags.insert(w.to_string(), takes);
            }
        }
    }
    let usage = text.lines().find(|l| l.starts_with("Usage:")).unwrap_or_default();
    let mut required = Vec::new();
    let mut depth = 0;
    for w in usage.split_whitespace() {
        if depth == 0 && w.starts_with("--") {
            required.push(w.to_string());
        }
        depth += w.matches('[').count() as i32 - w.matches(']').count() as i32;
    }
    let h = Help { text, flags, required };
    cache.lock().unwrap().insert(sub.to_string(), h.clone());
    h
}

/// The subcommands `bootfly --help` lists.
fn subcommands() -> BTreeSet<String> {
    let out = Command::new(BIN).arg("--help").output().expect("run bootfly --help");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    text.lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .collect()
}

/// A parsed `bootfly <sub> [--flag value]...` command line.
#[derive(Debug)]
struct Invocation {
    sub: String,
    flags: BTreeMap<String, String>,
}

/// Checks `argv` (program and arguments) against the binary and returns it parsed.
fn check_invocation(argv: &[String], what: &str) -> Invocation {
    assert!(!argv.is_empty(), "{what}: empty command");
    let exe = Path::new(BIN).file_stem().unwrap().to_str().unwrap();
    let program = Path::new(&argv[0]).file_name().and_then(|p| p.to_str()).unwrap_or_default();
    assert_eq!(program, exe, "{what}: runs `{}`, not the bootfly binary", argv[0]);
    let sub = argv.get(1).unwrap_or_else(|| panic!("{what}: no subcommand"));
    assert!(!sub.starts_with('-'), "{what}: `{sub}` where a subcommand belongs");
    let h = help(sub);
    let mut flags = BTreeMap::new();
    let mut rest = argv[2..].iter();
    while let Some(a) = rest.next() {
        assert!(a.starts_with("--"), "{what}: `bootfly {sub}` takes no positional argument (`{a}`)");
        let (flag, inline) = match a.split_once('=') {
            Some((f, v)) => (f.to_string(), Some(v.to_string())),
            None => (a.clone(), None),
        };
        let takes = *h.flags.get(&flag).unwrap_or_else(|| {
            panic!("{what}: `bootfly {sub}` has no flag `{flag}`; its --help:\n{}", h.text)
        });
        let value = match (takes, inline) {
            (true, Some(v)) => v,
            (true, None) => rest.next().unwrap_or_else(|| panic!("{what}: `{flag}` needs a value")).clone(),
            (false, None) => String::new(),
            (false, Some(_)) => panic!("{what}: `{flag}` takes no value"),
        };
        assert!(flags.insert(flag.clone(), value).is_none(), "{what}: `{flag}` given twice");
    }
    for r in &h.required {
        assert!(flags.contains_key(r), "{what}: `bootfly {sub}` requires `{r}`");
    }
    Invocation { sub: sub.clone(), flags }
}

// ---------------------------------------------------------------------------------------------
// The manifests.

struct Doc {
    file: String,
    v: Value,
}

impl Doc {
    fn kind(&self) -> &str {
        self.v["kind"].as_str().unwrap_or_default()
    }
    fn name(&self) -> &str {
        self.v["metadata"]["name"].as_str().unwrap_or_default()
    }
    fn what(&self) -> String {
        format!("{} {}/{}", self.file, self.kind(), self.name())
    }
}

/// Every YAML document in deploy/k8s, in file order.
fn docs() -> Vec<Doc> {
    let dir = root().join("deploy/k8s");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("deploy/k8s")
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "yaml" || e == "yml"))
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no manifests in deploy/k8s");
    let mut out = Vec::new();
    for f in files {
        let file = format!("deploy/k8s/{}", f.file_name().unwrap().to_string_lossy());
        let text = std::fs::read_to_string(&f).unwrap();
        for d in serde_yaml::Deserializer::from_str(&text) {
            let v = Value::deserialize(d).unwrap_or_else(|e| panic!("{file}: not YAML: {e}"));
            if !v.is_null() {
                out.push(Doc { file: file.clone(), v });
            }
        }
    }
    out
}

fn find<'a>(docs: &'a [Doc], kind: &str, name: &str) -> Option<&'a Doc> {
    docs.iter().find(|d| d.kind() == kind && d.name() == name)
}

fn str_map(v: &Value) -> BTreeMap<String, String> {
    v.as_mapping()
        .map(|m| {
            m.iter()
                .map(|(k, v)| {
                    let v = v.as_str().map(str::to_string).unwrap_or_else(|| format!("{v:?}"));
                    (k.as_str().unwrap_or_default().to_string(), v)
                })
                .collect()
        })
        .unwrap_or_default()
}

fn seq(v: &Value) -> &[Value] {
    v.as_sequence().map(Vec::as_slice).unwrap_or_default()
}

fn strings(v: &Value, what: &str) -> Vec<String> {
    seq(v)
        .iter()
        .map(|s| match s {
            Value::String(s) => s.clone(),
            other => panic!("{what}: `{other:?}` is not a string (quote numbers in command/args)"),
        })
        .collect()
}

/// One container of a workload's pod template.
struct Container<'a> {
    doc: &'a Doc,
    pod: &'a Value,
    c: &'a Value,
    argv: Vec<String>,
    inv: Invocation,
}

impl Container<'_> {
    fn what(&self) -> String {
        format!("{} container {}", self.doc.what(), self.c["name"].as_str().unwrap_or("?"))
    }
    fn labels(&self) -> BTreeMap<String, String> {
        str_map(&self.doc.v["spec"]["template"]["metadata"]["labels"])
    }
    fn env(&self, name: &str) -> Option<&Value> {
        seq(&self.c["env"]).iter().find(|e| e["name"].as_str() == Some(name))
    }
    /// (name, number) of each declared container port.
    fn ports(&self) -> Vec<(Option<String>, u16)> {
        seq(&self.c["ports"])
            .iter()
            .map(|p| {
                let n = p["containerPort"].as_u64().expect("containerPort is a number");
                (p["name"].as_str().map(str::to_string), u16::try_from(n).unwrap())
            })
            .collect()
    }
    /// The container port a probe or Service refers to, by number or by name.
    fn resolve_port(&self, port: &Value) -> Option<u16> {
        let ports = self.ports();
        match port {
            Value::Number(n) => ports.iter().map(|p| p.1).find(|&p| Some(u64::from(p)) == n.as_u64()),
            Value::String(s) => ports.iter().find(|p| p.0.as_deref() == Some(s.as_str())).map(|p| p.1),
            _ => None,
        }
    }
    /// The port of its `--listen` address (servers only).
    fn listen(&self) -> Option<std::net::SocketAddr> {
        self.inv.flags.get("--listen").map(|l| {
            l.parse().unwrap_or_else(|e| panic!("{}: --listen `{l}` is not host:port ({e})", self.what()))
        })
    }
    /// The volume mounted at the longest mountPath above `path`, with the rest of the path.
    fn mount_of(&self, path: &str) -> Option<(&Value, &Value, String)> {
        let mount = seq(&self.c["volumeMounts"])
            .iter()
            .filter(|m| {
                let mp = m["mountPath"].as_str().unwrap_or_default().trim_end_matches('/');
                path == mp || path.starts_with(&format!("{mp}/"))
            })
            .max_by_key(|m| m["mountPath"].as_str().unwrap_or_default().len())?;
        let name = mount["name"].as_str()?;
        let vol = seq(&self.pod["volumes"]).iter().find(|v| v["name"].as_str() == Some(name))?;
        let mp = mount["mountPath"].as_str().unwrap().trim_end_matches('/');
        Some((mount, vol, path[mp.len()..].trim_start_matches('/').to_string()))
    }
}

const WORKLOADS: &[&str] = &["Deployment", "StatefulSet", "DaemonSet", "Job"];

/// The image's ENTRYPOINT, which runs when a container gives no `command`.
fn entrypoint() -> Vec<String> {
    let df = dockerfile();
    let e = df.iter().rev().find(|(i, _)| i == "ENTRYPOINT").expect("the Dockerfile has an ENTRYPOINT");
    serde_json::from_str(&e.1).expect("ENTRYPOINT in exec (JSON) form")
}

/// Every container of every workload, checked against the binary on the way.
fn containers(docs: &[Doc]) -> Vec<Container<'_>> {
    let mut out = Vec::new();
    for d in docs.iter().filter(|d| WORKLOADS.contains(&d.kind())) {
        let pod = &d.v["spec"]["template"]["spec"];
        for c in seq(&pod["initContainers"]).iter().chain(seq(&pod["containers"])) {
            let what = format!("{} container {}", d.what(), c["name"].as_str().unwrap_or("?"));
            let mut argv = if c["command"].is_null() { entrypoint() } else { strings(&c["command"], &what) };
            argv.extend(strings(&c["args"], &what));
            let inv = check_invocation(&argv, &what);
            out.push(Container { doc: d, pod, c, argv, inv });
        }
    }
    out
}

fn server<'a>(cs: &'a [Container<'a>], sub: &str) -> &'a Container<'a> {
    let found: Vec<_> = cs.iter().filter(|c| c.inv.sub == sub).collect();
    assert_eq!(found.len(), 1, "want exactly one container running `bootfly {sub}`");
    found[0]
}

/// The containers whose pods a Service selects.
fn selected<'a>(svc: &Doc, cs: &'a [Container<'a>]) -> Vec<&'a Container<'a>> {
    let sel = str_map(&svc.v["spec"]["selector"]);
    assert!(!sel.is_empty(), "{}: no selector", svc.what());
    cs.iter().filter(|c| sel.iter().all(|(k, v)| c.labels().get(k) == Some(v))).collect()
}

/// Splits `host:port` (a `http://` prefix allowed, as the clients accept it).
fn host_port(addr: &str, what: &str) -> (String, u16) {
    let a = addr.strip_prefix("http://").unwrap_or(addr);
    let (h, p) = a.rsplit_once(':').unwrap_or_else(|| panic!("{what}: `{addr}` is not host:port"));
    (h.to_string(), p.parse().unwrap_or_else(|_| panic!("{what}: bad port in `{addr}`")))
}

/// The Service a `host:port` address names (`name`, `name.namespace`, `name.namespace.svc...`),
/// with the container behind that port.
fn service_behind<'a>(
    docs: &'a [Doc],
    cs: &'a [Container<'a>],
    addr: &str,
    what: &str,
) -> (&'a Doc, &'a Container<'a>, u16) {
    let (host, port) = host_port(addr, what);
    let name = host.split('.').next().unwrap();
    let svc = find(docs, "Service", name)
        .unwrap_or_else(|| panic!("{what}: `{addr}` names no Service in deploy/k8s"));
    let sp = seq(&svc.v["spec"]["ports"])
        .iter()
        .find(|p| p["port"].as_u64() == Some(u64::from(port)))
        .unwrap_or_else(|| panic!("{what}: Service {name} has no port {port}"));
    let target = if sp["targetPort"].is_null() { sp["port"].clone() } else { sp["targetPort"].clone() };
    let backends = selected(svc, cs);
    assert_eq!(backends.len(), 1, "{what}: Service {name} should select one workload's container");
    let c = backends[0];
    let cport = c
        .resolve_port(&target)
        .unwrap_or_else(|| panic!("{what}: Service {name} targetPort {target:?} is no port of {}", c.what()));
    (svc, c, cport)
}

#[test]
fn every_manifest_is_a_named_kubernetes_object() {
    let docs = docs();
    let mut seen = BTreeSet::new();
    for d in &docs {
        assert!(d.v["apiVersion"].as_str().is_some_and(|a| !a.is_empty()), "{}: no apiVersion", d.file);
        assert!(!d.kind().is_empty(), "{}: no kind", d.file);
        assert!(!d.name().is_empty(), "{}: no metadata.name", d.file);
        assert!(seen.insert((d.kind().to_string(), d.name().to_string())), "{}: defined twice", d.what());
    }
    for kind in ["ConfigMap", "Secret", "Deployment", "Service", "PersistentVolumeClaim"] {
        assert!(docs.iter().any(|d| d.kind() == kind), "no {kind} in deploy/k8s");
    }
    for d in docs.iter().filter(|d| WORKLOADS.contains(&d.kind())) {
        let sel = str_map(&d.v["spec"]["selector"]["matchLabels"]);
        let labels = str_map(&d.v["spec"]["template"]["metadata"]["labels"]);
        assert!(!sel.is_empty(), "{}: no selector", d.what());
        assert!(sel.iter().all(|(k, v)| labels.get(k) == Some(v)), "{}: selector misses its pods", d.what());
    }
}

#[test]
fn containers_run_real_subcommands_with_real_flags() {
    let docs = docs();
    let cs = containers(&docs);
    let subs: BTreeSet<&str> = cs.iter().map(|c| c.inv.sub.as_str()).collect();
    assert_eq!(subs, BTreeSet::from(["actor", "coordinator", "learner"]), "the service's three roles");
    for c in &cs {
        // `$(VAR)` in command/args is expanded by the kubelet from the container's env.
        for a in &c.argv {
            let mut s = a.as_str();
            while let Some(i) = s.find("$(") {
                let end = s[i..].find(')').map(|e| i + e).unwrap_or(s.len());
                let var = &s[i + 2..end];
                assert!(c.env(var).is_some(), "{}: `$({var})` in args but no env {var}", c.what());
                s = &s[end..];
            }
        }
        for probe in ["readinessProbe", "livenessProbe", "startupProbe"] {
            let p = &c.c[probe];
            if !p["exec"].is_null() {
                let argv = strings(&p["exec"]["command"], &c.what());
                check_invocation(&argv, &format!("{} {probe}", c.what()));
            }
        }
    }
    // The actors' pods all have PID 1: a default name (actor-PID) would not tell them apart.
    for c in cs.iter().filter(|c| c.inv.sub == "actor") {
        assert!(c.inv.flags.contains_key("--name"), "{}: give each actor a --name", c.what());
    }
}

#[test]
fn ports_listen_addresses_probes_and_services_agree() {
    let docs = docs();
    let cs = containers(&docs);
    for c in &cs {
        let ports = c.ports();
        match c.listen() {
            Some(addr) => {
                assert_eq!(
                    ports.iter().map(|p| p.1).collect::<Vec<_>>(),
                    vec![addr.port()],
                    "{}: containerPorts vs --listen {addr}",
                    c.what()
                );
                assert!(
                    !transport::is_loopback(addr.ip()),
                    "{}: --listen {addr} is not reachable from other pods",
                    c.what()
                );
            }
            None => assert!(ports.is_empty(), "{}: a port but no --listen", c.what()),
        }
        for probe in ["readinessProbe", "livenessProbe", "startupProbe"] {
            let p = &c.c[probe];
            if p.is_null() {
                continue;
            }
            let what = format!("{} {probe}", c.what());
            for kind in ["tcpSocket", "grpc", "httpGet"] {
                if !p[kind].is_null() {
                    let port = c.resolve_port(&p[kind]["port"]);
                    assert!(port.is_some(), "{what}: port {:?} is not a container port", p[kind]["port"]);
                }
            }
            // Health is behind the token interceptor like every RPC; a kubelet gRPC probe sends
            // no metadata, so it would always see UNAUTHENTICATED.
            assert!(
                p["grpc"].is_null() || (c.env(TOKEN_VAR).is_none() && !c.inv.flags.contains_key("--token")),
                "{what}: a `grpc:` probe cannot pass the token that this server requires"
            );
            if !p["exec"].is_null() {
                let inv = check_invocation(&strings(&p["exec"]["command"], &what), &what);
                if let Some(a) = inv.flags.get("--addr") {
                    let (host, port) = host_port(a, &what);
                    let listen = c.listen().expect("an exec probe that dials a server runs beside it");
                    assert_eq!(port, listen.port(), "{what}: dials {a}, the server listens on {listen}");
                    assert!(host == "127.0.0.1" || host == "localhost", "{what}: dial the pod itself");
                }
            }
        }
    }
    for svc in docs.iter().filter(|d| d.kind() == "Service") {
        let backends = selected(svc, &cs);
        assert!(!backends.is_empty(), "{}: selects no workload in deploy/k8s", svc.what());
        for sp in seq(&svc.v["spec"]["ports"]) {
            let target = if sp["targetPort"].is_null() { &sp["port"] } else { &sp["targetPort"] };
            for b in &backends {
                let port = b.resolve_port(target);
                assert!(
                    port.is_some(),
                    "{}: targetPort {target:?} is not a port of {}",
                    svc.what(),
                    b.what()
                );
                assert_eq!(port, b.listen().map(|a| a.port()), "{}: targetPort vs --listen", svc.what());
            }
        }
    }
}

#[test]
fn the_coordinator_dials_the_learner_service_and_actors_the_coordinator_service() {
    let docs = docs();
    let cs = containers(&docs);
    let coord = server(&cs, "coordinator");
    let learner_addr = &coord.inv.flags["--learner"];
    let (_, behind, port) = service_behind(&docs, &cs, learner_addr, &coord.what());
    assert_eq!(
        behind.inv.sub,
        "learner",
        "{}: --learner {learner_addr} reaches {}",
        coord.what(),
        behind.what()
    );
    assert_eq!(Some(port), behind.listen().map(|a| a.port()));
    for a in cs.iter().filter(|c| c.inv.sub == "actor") {
        let addr = &a.inv.flags["--coordinator"];
        let (_, behind, port) = service_behind(&docs, &cs, addr, &a.what());
        assert_eq!(
            behind.inv.sub,
            "coordinator",
            "{}: --coordinator {addr} reaches {}",
            a.what(),
            behind.what()
        );
        assert_eq!(Some(port), behind.listen().map(|a| a.port()));
    }
}

/// Dotted paths of every key in a TOML table (`teacher.ppo.epochs`).
fn toml_keys(v: &toml::Value, prefix: &str, out: &mut BTreeSet<String>) {
    if let toml::Value::Table(t) = v {
        for (k, v) in t {
            let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
            out.insert(key.clone());
            toml_keys(v, &key, out);
        }
    }
}

/// The text a `--config` path inside a container resolves to, via its ConfigMap volume.
fn config_text(docs: &[Doc], c: &Container<'_>, path: &str) -> (String, String) {
    let what = c.what();
    let (_, vol, rest) =
        c.mount_of(path).unwrap_or_else(|| panic!("{what}: --config {path} is on no mounted volume"));
    let cm_name =
        vol["configMap"]["name"].as_str().unwrap_or_else(|| panic!("{what}: {path} is not on a ConfigMap"));
    let cm = find(docs, "ConfigMap", cm_name).unwrap_or_else(|| panic!("{what}: no ConfigMap {cm_name}"));
    // With `items`, a file is a key under another path; without, each key is a file.
    let key = seq(&vol["configMap"]["items"])
        .iter()
        .find(|i| i["path"].as_str() == Some(rest.as_str()))
        .and_then(|i| i["key"].as_str())
        .unwrap_or(&rest)
        .to_string();
    let data = str_map(&cm.v["data"]);
    let text = data.get(&key).unwrap_or_else(|| panic!("{what}: ConfigMap {cm_name} has no key `{key}`"));
    (cm_name.to_string(), text.clone())
}

#[test]
fn the_run_config_loads_with_the_real_loader_and_is_configs_quick() {
    let docs = docs();
    let cs = containers(&docs);
    let mut used = BTreeSet::new();
    for c in cs.iter().filter(|c| c.inv.flags.contains_key("--config")) {
        let path = &c.inv.flags["--config"];
        let (cm, text) = config_text(&docs, c, path);
        used.insert(cm.clone());
        let cfg = coordinator::RunConfig::from_toml(&text)
            .unwrap_or_else(|e| panic!("{}: ConfigMap {cm}: {e}", c.what()));
        // Every key written is one the config has (not only what deny_unknown_fields catches).
        let mut written = BTreeSet::new();
        toml_keys(&toml::Value::Table(toml::from_str(&text).unwrap()), "", &mut written);
        let mut real = BTreeSet::new();
        toml_keys(&toml::Value::try_from(&cfg).unwrap(), "", &mut real);
        let unknown: Vec<_> = written.difference(&real).collect();
        assert!(unknown.is_empty(), "ConfigMap {cm}: keys the run config does not have: {unknown:?}");
        let quick = coordinator::RunConfig::from_toml(&read("configs/quick.toml")).unwrap();
        assert_eq!(cfg, quick, "ConfigMap {cm} has drifted from configs/quick.toml");
        // The coordinator evaluates on a builtin track (sim::Track::builtin).
        sim::Track::builtin(&cfg.teacher.env.track)
            .unwrap_or_else(|e| panic!("ConfigMap {cm}: teacher.env.track: {e}"));
    }
    assert_eq!(used.len(), 1, "the learner and the coordinator read one run config: {used:?}");
    let l = server(&cs, "learner");
    let c = server(&cs, "coordinator");
    assert_eq!(l.inv.flags["--config"], c.inv.flags["--config"]);
}

/// Standard base64 (Secret `data`).
fn base64(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    };
    let bits: Vec<u8> = s.bytes().filter(|&c| c != b'=' && !c.is_ascii_whitespace()).map(val).collect();
    bits.chunks(4)
        .flat_map(|ch| {
            let n = ch.iter().enumerate().fold(0u32, |n, (i, &b)| n | (u32::from(b) << (18 - 6 * i)));
            let bytes = [(n >> 16) as u8, (n >> 8) as u8, n as u8];
            bytes.into_iter().take(ch.len() - 1)
        })
        .collect()
}

#[test]
fn token_secret_config_and_volume_references_resolve() {
    let docs = docs();
    let cs = containers(&docs);
    // The variable the binary reads (its --help names it).
    assert!(help("learner").text.contains(&format!("${TOKEN_VAR}")), "the token variable is not {TOKEN_VAR}");
    assert!(help("actor").text.contains(&format!("${TOKEN_VAR}")));
    for c in &cs {
        let what = c.what();
        for e in seq(&c.c["env"]) {
            let r = &e["valueFrom"]["secretKeyRef"];
            if r.is_null() {
                continue;
            }
            let (name, key) = (r["name"].as_str().unwrap(), r["key"].as_str().unwrap());
            let s = find(&docs, "Secret", name).unwrap_or_else(|| panic!("{what}: no Secret {name}"));
            let value = match str_map(&s.v["stringData"]).get(key) {
                Some(v) => v.clone(),
                None => {
                    let b = str_map(&s.v["data"]).get(key).cloned();
                    let b = b.unwrap_or_else(|| panic!("{what}: Secret {name} has no key `{key}`"));
                    String::from_utf8(base64(&b)).unwrap()
                }
            };
            if e["name"].as_str() == Some(TOKEN_VAR) {
                transport::AuthToken::new(value)
                    .unwrap_or_else(|err| panic!("Secret {name}/{key} is no valid token: {err}"));
            }
        }
        // Every process here talks to a server that has the token, so every one needs it.
        let tok = c.env(TOKEN_VAR);
        assert!(tok.is_some() || c.inv.flags.contains_key("--token"), "{what}: no {TOKEN_VAR}");
        if let Some(addr) = c.listen() {
            let t = tok.map(|_| transport::AuthToken::new("x").unwrap());
            transport::check_bind(addr, t.as_ref()).unwrap_or_else(|e| panic!("{what}: {e}"));
        }
        for v in seq(&c.pod["volumes"]) {
            if let Some(n) = v["configMap"]["name"].as_str() {
                assert!(find(&docs, "ConfigMap", n).is_some(), "{what}: no ConfigMap {n}");
            }
            if let Some(n) = v["persistentVolumeClaim"]["claimName"].as_str() {
                assert!(find(&docs, "PersistentVolumeClaim", n).is_some(), "{what}: no PVC {n}");
            }
            if let Some(n) = v["secret"]["secretName"].as_str() {
                assert!(find(&docs, "Secret", n).is_some(), "{what}: no Secret {n}");
            }
        }
        for m in seq(&c.c["volumeMounts"]) {
            let n = m["name"].as_str().unwrap();
            let declared = seq(&c.pod["volumes"]).iter().any(|v| v["name"].as_str() == Some(n));
            assert!(declared, "{what}: mounts undeclared volume {n}");
        }
        // What a service writes must land on a writable volume (the root filesystem may be read-only
        // and is lost with the pod anyway).
        for flag in ["--run-dir", "--addr-file"] {
            if let Some(p) = c.inv.flags.get(flag) {
                let (m, _, _) = c.mount_of(p).unwrap_or_else(|| panic!("{what}: {flag} {p} is on no volume"));
                assert!(m["readOnly"].as_bool() != Some(true), "{what}: {flag} {p} is read-only");
            }
        }
    }
}

#[test]
fn one_learner_keeps_its_checkpoint_on_a_claim_and_actors_scale() {
    let docs = docs();
    let cs = containers(&docs);
    let l = server(&cs, "learner");
    assert_eq!(l.doc.v["spec"]["replicas"].as_u64(), Some(1), "{}: one learner", l.doc.what());
    assert_eq!(
        l.doc.v["spec"]["strategy"]["type"].as_str(),
        Some("Recreate"),
        "{}: two learners must never run at once on one checkpoint",
        l.doc.what()
    );
    let run_dir = &l.inv.flags["--run-dir"];
    let (_, vol, _) = l.mount_of(run_dir).unwrap();
    assert!(
        vol["persistentVolumeClaim"]["claimName"].is_string(),
        "{}: --run-dir {run_dir} (the checkpoint) must be on a PersistentVolumeClaim",
        l.what()
    );
    for c in cs.iter().filter(|c| c.inv.sub == "actor") {
        assert_eq!(c.doc.kind(), "Deployment", "{}: actors are a Deployment", c.what());
        assert!(c.doc.v["spec"]["replicas"].as_u64().is_some_and(|r| r >= 1), "{}", c.what());
    }
}

// ---------------------------------------------------------------------------------------------
// The Dockerfile.

/// (INSTRUCTION, rest) per instruction, continuation lines joined, comments dropped.
fn dockerfile() -> Vec<(String, String)> {
    let text = read("deploy/Dockerfile");
    let mut out = Vec::new();
    let mut cur = String::new();
    for line in text.lines() {
        let t = line.trim();
        if t.starts_with('#') || (t.is_empty() && cur.is_empty()) {
            continue;
        }
        match t.strip_suffix('\\') {
            Some(part) => {
                cur.push_str(part);
                cur.push(' ');
            }
            None => {
                cur.push_str(t);
                if let Some((i, rest)) = cur.trim().split_once(char::is_whitespace) {
                    out.push((i.to_ascii_uppercase(), rest.trim().to_string()));
                }
                cur.clear();
            }
        }
    }
    out
}

/// Whether .dockerignore keeps `rel` (a repository path) out of the build context.
fn docker_ignored(rel: &str) -> bool {
    let mut ignored = false;
    for line in read(".dockerignore").lines().map(str::trim) {
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let (neg, pat) = match line.strip_prefix('!') {
            Some(p) => (true, p),
            None => (false, line),
        };
        let pat = pat.trim_start_matches('/').trim_end_matches('/');
        let hit = if let Some(ext) = pat.strip_prefix("**/*") {
            rel.ends_with(ext)
        } else {
            assert!(!pat.contains('*') && !pat.contains('?'), "test does not match .dockerignore `{pat}`");
            rel == pat || rel.starts_with(&format!("{pat}/"))
        };
        if hit {
            ignored = !neg;
        }
    }
    ignored
}

#[test]
fn the_dockerfile_builds_the_root_package_and_copies_what_exists() {
    let manifest = toml::Value::Table(toml::from_str(&read("Cargo.toml")).unwrap());
    let package = manifest["package"]["name"].as_str().unwrap();
    let rust = manifest["package"]["rust-version"].as_str().unwrap();
    let version = manifest["package"]["version"].as_str().unwrap();
    let df = dockerfile();
    let from: Vec<&str> = df.iter().filter(|(i, _)| i == "FROM").map(|(_, r)| r.as_str()).collect();
    assert!(from.len() >= 2, "multi-stage: a builder and a runtime");
    let builder = from[0].split_whitespace().next().unwrap();
    assert!(
        builder == format!("rust:{rust}") || builder.starts_with(&format!("rust:{rust}-")),
        "the builder `{builder}` is not the official rust:{rust} image (Cargo.toml rust-version)"
    );
    let build = df
        .iter()
        .find(|(i, r)| i == "RUN" && r.contains("cargo build"))
        .map(|(_, r)| r.clone())
        .expect("a RUN cargo build");
    for want in ["--release", "--locked", &format!("-p {package}")] {
        assert!(build.contains(want), "`{build}` lacks `{want}`");
    }
    assert!(build.contains(&format!("target/release/{package}")), "the binary is target/release/{package}");
    assert!(!from.last().unwrap().starts_with("rust"), "the runtime stage is not the Rust image");

    for (i, rest) in df.iter().filter(|(i, _)| i == "COPY" || i == "ADD") {
        let words: Vec<&str> = rest.split_whitespace().collect();
        if words.iter().any(|w| w.starts_with("--from")) {
            continue;
        }
        let paths: Vec<&str> = words.iter().copied().filter(|w| !w.starts_with("--")).collect();
        assert!(paths.len() >= 2, "{i} {rest}");
        for src in &paths[..paths.len() - 1] {
            let rel = src.trim_start_matches("./").trim_end_matches('/');
            if rel == "." || rel.is_empty() {
                // The whole context: what the workspace build reads must not be ignored.
                let members = manifest["workspace"]["members"].as_array().unwrap();
                let needed = ["Cargo.toml", "Cargo.lock", "src", "configs"]
                    .into_iter()
                    .chain(members.iter().map(|m| m.as_str().unwrap()));
                for n in needed {
                    assert!(root().join(n).exists(), "{n} does not exist");
                    assert!(!docker_ignored(n), ".dockerignore leaves {n} out of the build");
                }
                continue;
            }
            assert!(root().join(rel).exists(), "{i} {src}: no such path in the repository");
            assert!(!docker_ignored(rel), "{i} {src}: excluded by .dockerignore");
        }
    }
    for out in ["target", "runs"] {
        assert!(docker_ignored(out), ".dockerignore must keep {out}/ out of the context");
    }
    assert_eq!(entrypoint(), vec![package.to_string()]);
    assert!(df.iter().any(|(i, r)| i == "STOPSIGNAL" && r == "SIGINT"), "the services stop on SIGINT");

    // The manifests run this image, as the user it creates.
    let user = df.iter().rev().find(|(i, _)| i == "USER").map(|(_, r)| r.clone()).expect("a USER");
    let uid: u64 = user.split(':').next().unwrap().parse().expect("USER is numeric (runAsNonRoot)");
    assert_ne!(uid, 0, "the runtime user is not root");
    let docs = docs();
    for c in containers(&docs) {
        let image = c.c["image"].as_str().unwrap();
        assert_eq!(image, format!("{package}:{version}"), "{}: image tag = package version", c.what());
        let ctx = &c.pod["securityContext"];
        assert_eq!(ctx["runAsUser"].as_u64(), Some(uid), "{}: runAsUser", c.what());
        assert_eq!(ctx["runAsNonRoot"].as_bool(), Some(true), "{}", c.what());
    }
}

// ---------------------------------------------------------------------------------------------
// deploy/local.sh and the README's commands.

/// The `bootfly SUB --flag...` commands in `text`: after a word that is the binary (`"$bin"`,
/// `bootfly`, `target/release/bootfly`, an image `bootfly:TAG`) comes a subcommand and its flags,
/// up to the end of the (backslash-joined) line or a shell operator.
fn commands_in(text: &str, bin_words: &[&str]) -> Vec<(String, Vec<String>)> {
    let joined = text.replace("\\\n", " ");
    let subs = subcommands();
    let mut out = Vec::new();
    for line in joined.lines() {
        let words: Vec<&str> = line.split_whitespace().collect();
        for (i, w) in words.iter().enumerate() {
            let is_bin = bin_words.iter().any(|b| {
                w == b
                    || w.strip_prefix(b).is_some_and(|r| r.starts_with(':'))
                    || w.ends_with(&format!("/{b}"))
            });
            let Some(sub) = words.get(i + 1).filter(|_| is_bin) else { continue };
            if !sub.chars().all(|c| c.is_ascii_lowercase()) {
                continue;
            }
            assert!(subs.contains(*sub), "`{line}`: `{sub}` is not a bootfly subcommand ({subs:?})");
            let mut flags = Vec::new();
            for t in &words[i + 2..] {
                if ["|", "||", "&", "&&", ";", ")"].contains(t) || t.starts_with('>') || t.starts_with("2>") {
                    break;
                }
                // `--flag`, also inside `${v:+--flag "$v"}` or `(--flag`.
                for (j, _) in t.match_indices("--") {
                    let before = t[..j].chars().last();
                    if before.is_none_or(|b| b == '+' || b == '(') {
                        let name: String = t[j + 2..]
                            .chars()
                            .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
                            .collect();
                        if !name.is_empty() {
                            flags.push(format!("--{name}"));
                        }
                    }
                }
            }
            out.push((sub.to_string(), flags));
        }
    }
    out
}

#[test]
fn local_sh_is_valid_bash_and_calls_real_flags() {
    let script = root().join("deploy/local.sh");
    let out = Command::new("bash").arg("-n").arg(&script).output().expect("bash");
    assert!(out.status.success(), "bash -n deploy/local.sh:\n{}", String::from_utf8_lossy(&out.stderr));
    let text = read("deploy/local.sh");
    assert!(text.lines().any(|l| l.trim() == "set -euo pipefail"), "local.sh runs under set -euo pipefail");
    let cmds = commands_in(&text, &["\"$bin\""]);
    let subs: BTreeSet<&str> = cmds.iter().map(|c| c.0.as_str()).collect();
    for want in ["learner", "coordinator", "actor", "train", "status"] {
        assert!(subs.contains(want), "local.sh never runs `bootfly {want}`");
    }
    for (sub, flags) in &cmds {
        let h = help(sub);
        for f in flags {
            assert!(h.flags.contains_key(f), "local.sh: `bootfly {sub}` has no flag `{f}`");
        }
        for r in &h.required {
            assert!(flags.contains(r), "local.sh: `bootfly {sub}` requires `{r}`");
        }
    }
    assert!(text.contains("cargo build --release --locked -p bootfly"), "local.sh builds the release binary");
}

#[test]
fn the_deploy_readme_shows_real_commands() {
    let text = read("deploy/README.md");
    let mut code = String::new();
    let mut fenced = false;
    for l in text.lines() {
        if l.trim_start().starts_with("```") {
            fenced = !fenced;
        } else if fenced {
            code += l;
            code += "\n";
        }
    }
    let cmds = commands_in(&code, &["bootfly"]);
    for sub in ["status", "learner", "coordinator", "actor"] {
        assert!(cmds.iter().any(|c| c.0 == sub), "deploy/README.md shows no `bootfly {sub}`");
    }
    for (sub, flags) in &cmds {
        let h = help(sub);
        for f in flags {
            assert!(h.flags.contains_key(f), "deploy/README.md: `bootfly {sub}` has no flag `{f}`");
        }
    }
    for path in ["deploy/local.sh", "deploy/Dockerfile", "deploy/k8s"] {
        assert!(text.contains(path), "deploy/README.md does not mention {path}");
    }
    assert!(
        read("README.md").contains("deploy/README.md"),
        "README.md's More list points to deploy/README.md"
    );
}

fn tiny_config(dir: &Path, total_steps: u64) -> PathBuf {
    let text = format!(
        "[plan]\nname = \"tiny\"\neval_every_samples = 0\n\
         [service]\nactor_envs = 8\nheartbeat_interval_ms = 100\nlease_ms = 1000\npoll_ms = 50\n\
         [learner]\ncheckpoint_every = 1\nqueue_batches = 2\n\
         [teacher]\nnum_envs = 16\nrollout_steps = 32\ntotal_steps = {total_steps}\n\
         [teacher.ppo]\nepochs = 1\nminibatches = 2\n\
         [teacher.env]\ntrack = \"kidney\"\n\
         [teacher.eval]\ntrials = 2\nmax_laps = 1\nmax_steps = 60\n"
    );
    let p = dir.join("tiny.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn local_sh(args: &[&str]) -> Command {
    let mut c = Command::new("bash");
    c.arg(root().join("deploy/local.sh")).args(["--bin", BIN, "--status-every", "0"]).args(args);
    c.env_remove(TOKEN_VAR).stdin(Stdio::null());
    c
}

fn wait_within(child: &mut std::process::Child, within: Duration, what: &str) -> std::process::ExitStatus {
    let deadline = Instant::now() + within;
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("{what} did not finish within {within:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn pid_alive(pid: &str) -> bool {
    // A zombie (exited, not yet reaped) counts as gone.
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .is_ok_and(|s| s.rsplit_once(')').is_some_and(|(_, rest)| !rest.trim_start().starts_with('Z')))
}

#[test]
fn local_sh_runs_a_tiny_run_to_the_end_in_separate_processes() {
    let dir = temp_dir("deploy-local");
    let cfg = tiny_config(&dir, 2048);
    let run = dir.join("run");
    let mut c =
        local_sh(&["--config", cfg.to_str().unwrap(), "--actors", "2", "--run-dir", run.to_str().unwrap()])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
    let status = wait_within(&mut c, Duration::from_secs(120), "local.sh");
    let out = c.wait_with_output().unwrap();
    let log = |n: &str| std::fs::read_to_string(run.join(n)).unwrap_or_default();
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(status.success(), "{text}\n{}", log("coordinator.log"));
    assert!(log("coordinator.log").contains("run finished: 2048/2048 samples"), "{text}");
    let pids = log("local.pids");
    let names: Vec<&str> = pids.lines().filter_map(|l| l.split_whitespace().next()).collect();
    assert_eq!(names, ["learner", "coordinator", "actor-0", "actor-1"]);
    for n in &names {
        assert!(run.join(format!("{n}.log")).exists(), "no {n}.log");
    }
    for f in ["run.toml", "run.mcap", "learner/policy.bin", "learner/checkpoint/service.json"] {
        assert!(run.join(f).exists(), "no {f} in the run directory");
    }
    for l in pids.lines() {
        let pid = l.split_whitespace().nth(1).unwrap();
        assert!(!pid_alive(pid), "{l} still runs after local.sh ended");
    }

    // --train hands the same config to one `bootfly train`.
    let run2 = dir.join("train");
    let out = local_sh(&["--config", cfg.to_str().unwrap(), "--train", "--run-dir", run2.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(run2.join("summary.json").exists(), "bootfly train did not run");
}

#[test]
fn local_sh_stops_every_process_on_ctrl_c() {
    let dir = temp_dir("deploy-local-int");
    let cfg = tiny_config(&dir, 16 * 32 * 100_000);
    let run = dir.join("run");
    let mut c =
        local_sh(&["--config", cfg.to_str().unwrap(), "--actors", "2", "--run-dir", run.to_str().unwrap()])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
    // Wait until both actors have registered: everything is up.
    let deadline = Instant::now() + Duration::from_secs(60);
    while (0..2).any(|i| {
        !std::fs::read_to_string(run.join(format!("actor-{i}.log")))
            .unwrap_or_default()
            .contains("registered")
    }) {
        assert!(Instant::now() < deadline, "the actors never registered");
        assert!(c.try_wait().unwrap().is_none(), "local.sh ended early");
        std::thread::sleep(Duration::from_millis(20));
    }
    let pids = std::fs::read_to_string(run.join("local.pids")).unwrap();
    let st = Command::new("kill").args(["-INT", &c.id().to_string()]).status().unwrap();
    assert!(st.success());
    let status = wait_within(&mut c, Duration::from_secs(30), "local.sh after SIGINT");
    let mut err = String::new();
    std::io::Read::read_to_string(c.stderr.as_mut().unwrap(), &mut err).unwrap();
    assert_eq!(status.code(), Some(130), "{err}");
    for l in pids.lines() {
        let pid = l.split_whitespace().nth(1).unwrap();
        assert!(!pid_alive(pid), "{l} still runs after Ctrl-C");
    }
    // They stopped on the SIGINT they handle, not on a SIGKILL: the learner kept its checkpoint.
    assert!(!err.contains("killing"), "{err}");
    let learner = std::fs::read_to_string(run.join("learner.log")).unwrap();
    assert!(learner.contains("the checkpoint is kept"), "{learner}");
}
