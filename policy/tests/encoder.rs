//! The frozen image encoder: shapes, determinism, batching, the artifact round trip and the
//! artifact's validation (resolution, format version, truncation).

use policy::burn::tensor::Device;
use policy::encoder::{ENCODER_FORMAT_VERSION, EncoderConfig, FrameEncoder, FrozenEncoder, InputNorm};
use sim::Rng;

fn frames(n: usize, w: usize, h: usize, seed: u64) -> Vec<u8> {
    let mut rng = Rng::new(seed);
    (0..n * w * h * 3).map(|_| (rng.next_u64() & 0xff) as u8).collect()
}

fn small() -> EncoderConfig {
    EncoderConfig {
        channels: vec![8, 8, 16],
        kernels: vec![5, 3, 3],
        embed: 32,
        ..EncoderConfig::compact(24, 16)
    }
}

#[test]
fn default_network_shapes() {
    let cfg = EncoderConfig::compact(96, 64);
    assert_eq!(cfg.feature_sizes(), [(16, 24), (16, 24), (8, 12), (4, 6)]);
    assert_eq!((cfg.stem_channels(), cfg.flat_dim()), (48, 64 * 4 * 6));
    assert!(EncoderConfig { patch: 5, ..cfg.clone() }.validate().is_err(), "5 does not divide 96×64");
    let enc = FrozenEncoder::random(&cfg, 1, &Device::flex()).unwrap();
    assert_eq!((enc.resolution(), enc.embed_dim(), enc.frame_len()), ((96, 64), 128, 96 * 64 * 3));
    let mut out = vec![0.0; 2 * 128];
    enc.encode(&frames(2, 96, 64, 3), 2, &mut out).unwrap();
    assert!(out.iter().all(|v| v.is_finite() && *v >= 0.0), "ReLU embeddings");
    assert!(out.iter().any(|v| *v > 0.0));
}

#[test]
fn encoding_is_deterministic_batch_independent_and_round_trips() {
    let d = Device::flex();
    let cfg = small();
    let norm = InputNorm { mean: [0.4, 0.5, 0.6], std: [0.2, 0.25, 0.3] };
    let base = FrozenEncoder::random(&cfg, 7, &d).unwrap();
    let enc = FrozenEncoder::from_parts(cfg.clone(), norm.clone(), base.module().clone()).unwrap();
    let n = 5;
    let x = frames(n, 24, 16, 11);
    let mut a = vec![0.0; n * 32];
    let mut b = vec![0.0; n * 32];
    enc.encode(&x, n, &mut a).unwrap();
    enc.encode(&x, n, &mut b).unwrap();
    assert_eq!(a, b, "same frames, same embeddings");
    // One frame at a time gives the batch's rows (up to the kernels' rounding).
    for i in 0..n {
        let mut one = vec![0.0; 32];
        enc.encode(&x[i * 24 * 16 * 3..(i + 1) * 24 * 16 * 3], 1, &mut one).unwrap();
        for (p, q) in one.iter().zip(&a[i * 32..(i + 1) * 32]) {
            assert!((p - q).abs() <= 1e-4 * (1.0 + q.abs()), "row {i}: {p} vs {q}");
        }
    }
    let bytes = enc.to_bytes().unwrap();
    let back = FrozenEncoder::from_bytes_for(&bytes, &d, 24, 16).unwrap();
    assert_eq!(back.norm(), &norm);
    assert_eq!(back.config(), &cfg);
    let mut c = vec![0.0; n * 32];
    back.encode(&x, n, &mut c).unwrap();
    assert_eq!(a, c, "the artifact reproduces the embeddings exactly");
    assert_eq!(back.to_bytes().unwrap(), bytes, "re-saving gives the same bytes");
    assert_eq!(FrozenEncoder::read_config(&bytes).unwrap(), cfg, "the header alone gives the config");
    // Normalisation matters: the identity norm gives other embeddings.
    let mut e = vec![0.0; n * 32];
    base.encode(&x, n, &mut e).unwrap();
    assert_ne!(a, e);
    // Wrong buffer sizes are errors.
    assert!(enc.encode(&x[1..], n, &mut a).is_err());
    assert!(enc.encode(&x, n, &mut a[1..]).is_err());
}

#[test]
fn a_wrong_resolution_or_version_is_refused_clearly() {
    let d = Device::flex();
    let enc = FrozenEncoder::random(&small(), 2, &d).unwrap();
    let bytes = enc.to_bytes().unwrap();
    let err = FrozenEncoder::from_bytes_for(&bytes, &d, 96, 64).unwrap_err().to_string();
    assert!(err.contains("24×16") && err.contains("96×64"), "{err}");

    // Same header with another version number.
    let json_len = u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize;
    let json = std::str::from_utf8(&bytes[12..12 + json_len]).unwrap();
    let want = format!("\"format_version\":{ENCODER_FORMAT_VERSION}");
    assert!(json.contains(&want), "{json}");
    let other = json.replace(&want, "\"format_version\":99");
    let mut forged = bytes[..8].to_vec();
    forged.extend_from_slice(&(other.len() as u32).to_le_bytes());
    forged.extend_from_slice(other.as_bytes());
    forged.extend_from_slice(&bytes[12 + json_len..]);
    let err = FrozenEncoder::from_bytes(&forged, &d).unwrap_err().to_string();
    assert!(err.contains("version 99"), "{err}");
    let err = FrozenEncoder::read_config(&forged).unwrap_err().to_string();
    assert!(err.contains("version 99"), "the header check is the same: {err}");

    assert!(FrozenEncoder::from_bytes(&bytes[..bytes.len() - 3], &d).is_err(), "truncated");
    assert!(FrozenEncoder::read_config(&bytes[..bytes.len() - 3]).is_err(), "truncated weights");
    let mut longer = bytes.clone();
    longer.push(0);
    assert!(FrozenEncoder::read_config(&longer).is_err(), "trailing bytes");
    assert!(FrozenEncoder::read_config(&bytes).is_ok());
    let mut policy_magic = bytes.clone();
    policy_magic[..8].copy_from_slice(b"BFLYPOL1");
    assert!(FrozenEncoder::from_bytes(&policy_magic, &d).is_err(), "not an encoder file");
    assert!(FrozenEncoder::read_config(&policy_magic).is_err(), "not an encoder file");
}

/// Space-to-depth puts colour c of the pixel at (dx, dy) in each block into channel
/// (c·p + dy)·p + dx, at the block's position.
#[test]
fn the_stem_rearranges_pixels_into_channels() {
    let (w, h, p) = (4usize, 2usize, 2usize);
    // pixel (x, y) has colours (10y + x, 100 + 10y + x, 200 + 10y + x)
    let frame: Vec<u8> = (0..h)
        .flat_map(|y| (0..w).flat_map(move |x| (0..3).map(move |c| (100 * c + 10 * y + x) as u8)))
        .collect();
    let t = InputNorm::default().to_tensor(&frame, 1, (w, h), p, &Device::flex()).unwrap();
    assert_eq!(t.dims(), [1, 12, 1, 2]);
    let v = t.into_data().try_into_vec::<f32>().unwrap();
    for (c, dy, dx, bx) in [(0usize, 0usize, 0usize, 0usize), (1, 1, 0, 1), (2, 1, 1, 0), (0, 0, 1, 1)] {
        let ch = (c * p + dy) * p + dx;
        let (x, y) = (bx * p + dx, dy);
        // the stem scales by 1/255 (a multiply), so the round trip is exact only to f32 rounding
        let got = v[ch * 2 + bx] * 255.0;
        let want = (100 * c + 10 * y + x) as f32;
        assert!((got - want).abs() < 1e-3, "c{c} dy{dy} dx{dx} bx{bx}: {got} vs {want}");
    }
    assert!(InputNorm::default().to_tensor(&frame, 1, (w, h), 3, &Device::flex()).is_err());
}

#[test]
fn input_norm_fits_channel_statistics() {
    // Two pixels: (0, 100, 255) and (255, 100, 255).
    let n = InputNorm::fit(&[0, 100, 255, 255, 100, 255]);
    assert!((n.mean[0] - 0.5).abs() < 1e-6 && (n.std[0] - 0.5).abs() < 1e-6);
    assert!((n.mean[1] - 100.0 / 255.0).abs() < 1e-6);
    assert_eq!(n.std[1], 1.0, "a constant channel is left unscaled");
    assert!(n.validate().is_ok());
    assert!(InputNorm { mean: [0.0; 3], std: [0.0, 1.0, 1.0] }.validate().is_err());
}
