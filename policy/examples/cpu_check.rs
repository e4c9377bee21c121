//! Does this build's matmul path run on the current CPU, and which kernels can it use?
//!
//! The `x86-v4` feature compiles gemm's AVX-512 kernels in; gemm selects them at run time only
//! when the CPU reports AVX-512F. Run this under an emulated CPU without AVX-512 to check the
//! fallback, e.g. `qemu-x86_64 -cpu max target/release/examples/cpu_check` (QEMU 7.2's TCG has
//! AVX2 but no AVX-512).

use policy::burn::tensor::{Device, Tensor, TensorData};

fn main() {
    #[cfg(target_arch = "x86_64")]
    println!(
        "avx2 {} fma {} avx512f {}",
        std::arch::is_x86_feature_detected!("avx2"),
        std::arch::is_x86_feature_detected!("fma"),
        std::arch::is_x86_feature_detected!("avx512f")
    );
    println!("x86-v4 feature compiled in: {}", cfg!(feature = "x86-v4"));
    let n = 192;
    let a: Vec<f32> = (0..n * n).map(|i| ((i * 7 % 13) as f32 - 6.0) / 7.0).collect();
    let b: Vec<f32> = (0..n * n).map(|i| ((i * 5 % 11) as f32 - 5.0) / 5.0).collect();
    let d = Device::flex();
    let ta = Tensor::<2>::from_data(TensorData::new(a.clone(), [n, n]), &d);
    let tb = Tensor::<2>::from_data(TensorData::new(b.clone(), [n, n]), &d);
    let c = ta.matmul(tb).into_data().try_into_vec::<f32>().expect("f32");
    let mut max_err = 0.0f32;
    for i in 0..n {
        for j in 0..n {
            let want: f32 = (0..n).map(|k| a[i * n + k] * b[k * n + j]).sum();
            max_err = max_err.max((want - c[i * n + j]).abs());
        }
    }
    println!("matmul {n}x{n}: max abs error vs naive {max_err:.2e}");
    assert!(max_err < 1e-3, "matmul result wrong");
    println!("ok");
}
