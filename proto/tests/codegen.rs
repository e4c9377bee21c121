//! The generated code is current: `build.rs` compiles every `.proto` file in the tree, and every
//! service and message declared there is in the descriptor set that the code was generated with
//! (and that reflection serves).

use std::collections::BTreeSet;
use std::path::Path;

use proto::Message;

fn proto_files() -> Vec<std::path::PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("proto/bootfly/v1");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "proto"))
        .collect();
    files.sort();
    files
}

/// Top-level `service X` and `message X` names of a file (nested messages are not used).
fn declared(src: &str, keyword: &str) -> BTreeSet<String> {
    src.lines()
        .filter_map(|l| l.strip_prefix(keyword)?.split_whitespace().next().map(str::to_owned))
        .collect()
}

#[test]
fn every_proto_file_and_declaration_is_in_the_descriptor_set() {
    let fds = prost_types::FileDescriptorSet::decode(proto::FILE_DESCRIPTOR_SET).unwrap();
    let files = proto_files();
    assert!(files.len() >= 5, "expected the bootfly.v1 files, found {files:?}");
    for path in files {
        let rel = format!("bootfly/v1/{}", path.file_name().unwrap().to_str().unwrap());
        let fd = fds
            .file
            .iter()
            .find(|f| f.name() == rel)
            .unwrap_or_else(|| panic!("{rel} is not compiled: add it to PROTOS in proto/build.rs"));
        assert_eq!(fd.package(), "bootfly.v1");
        let src = std::fs::read_to_string(&path).unwrap();
        let services: BTreeSet<_> = fd.service.iter().map(|s| s.name().to_owned()).collect();
        let messages: BTreeSet<_> = fd.message_type.iter().map(|m| m.name().to_owned()).collect();
        assert_eq!(services, declared(&src, "service "), "{rel}: services differ from the generated code");
        assert_eq!(messages, declared(&src, "message "), "{rel}: messages differ from the generated code");
    }
}

#[test]
fn the_generated_services_have_the_expected_names() {
    use proto::v1::{
        actor_service_server::SERVICE_NAME as ACTORS, policy_service_server::SERVICE_NAME as POLICY,
        status_service_server::SERVICE_NAME as STATUS,
        transition_service_server::SERVICE_NAME as TRANSITIONS,
    };
    assert_eq!(
        [TRANSITIONS, POLICY, ACTORS, STATUS],
        [
            "bootfly.v1.TransitionService",
            "bootfly.v1.PolicyService",
            "bootfly.v1.ActorService",
            "bootfly.v1.StatusService"
        ]
    );
}
