//! Which burn backend and devices a run uses.
//!
//! - `flex` (default, always compiled): burn's pure-Rust CPU backend, multi-threaded (rayon)
//!   and SIMD. One device.
//! - `wgpu` (feature `wgpu`): any GPU through wgpu (Vulkan, Metal, DX12); `--devices i,j`
//!   picks discrete GPUs by index.
//! - `cuda` (feature `cuda`): NVIDIA GPUs by CUDA index.
//! - `tch` (feature `tch`): LibTorch through burn-tch, on CUDA devices `cuda:i` by index;
//!   `tch-cpu` is LibTorch's `cpu` device (the CPU check of the same code path). The binary
//!   links the PyTorch libraries it finds at run time (`scripts/build-gpu.sh`), so it runs on
//!   a machine that has PyTorch and nothing else.
//!
//! Several devices train data-parallel (see [`crate::train`]): the batch is split over them,
//! each computes the gradients of its share, and the gradients are summed on the first device,
//! where Adam steps; the updated model is forked to the others for the next iteration.

use burn::tensor::Device;

use crate::error::{DoaeError, Result};

/// A burn backend by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    #[default]
    Flex,
    Wgpu,
    Cuda,
    /// LibTorch on CUDA: `cuda:i` for each device index.
    Tch,
    /// LibTorch on the CPU: its one `cpu` device, once per index given (so that two indices
    /// exercise the data-parallel path with the same device twice).
    #[serde(rename = "tch-cpu")]
    TchCpu,
}

impl std::str::FromStr for BackendKind {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "flex" | "cpu" => Ok(Self::Flex),
            "wgpu" => Ok(Self::Wgpu),
            "cuda" => Ok(Self::Cuda),
            "tch" | "tch:cuda" | "libtorch" => Ok(Self::Tch),
            "tch-cpu" | "tch:cpu" => Ok(Self::TchCpu),
            other => Err(format!("unknown backend `{other}` (flex, wgpu, cuda, tch or tch-cpu)")),
        }
    }
}

impl std::fmt::Display for BackendKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Flex => "flex",
            Self::Wgpu => "wgpu",
            Self::Cuda => "cuda",
            Self::Tch => "tch",
            Self::TchCpu => "tch-cpu",
        })
    }
}

/// Whether this build has the backend.
pub fn is_compiled(kind: BackendKind) -> bool {
    match kind {
        BackendKind::Flex => true,
        BackendKind::Wgpu => cfg!(feature = "wgpu"),
        BackendKind::Cuda => cfg!(feature = "cuda"),
        BackendKind::Tch | BackendKind::TchCpu => cfg!(feature = "tch"),
    }
}

/// The plain (inference) devices for `kind` and the device indices (empty: device 0).
pub fn devices(kind: BackendKind, indices: &[usize]) -> Result<Vec<Device>> {
    let indices: Vec<usize> = if indices.is_empty() { vec![0] } else { indices.to_vec() };
    match kind {
        BackendKind::Flex => {
            if indices.len() > 1 {
                return Err(DoaeError::Config {
                    what: "the flex CPU backend has one device; drop `--devices` (tch-cpu repeats its CPU device)"
                        .into(),
                });
            }
            Ok(vec![Device::flex()])
        }
        BackendKind::Wgpu => wgpu_devices(&indices),
        BackendKind::Cuda => cuda_devices(&indices),
        BackendKind::Tch => tch_devices(&indices, true),
        BackendKind::TchCpu => tch_devices(&indices, false),
    }
}

/// The training devices: [`devices`] with autodiff.
pub fn training_devices(kind: BackendKind, indices: &[usize]) -> Result<Vec<Device>> {
    Ok(devices(kind, indices)?.into_iter().map(Device::autodiff).collect())
}

#[cfg(feature = "wgpu")]
fn wgpu_devices(indices: &[usize]) -> Result<Vec<Device>> {
    Ok(indices.iter().map(|&i| Device::wgpu(burn::tensor::DeviceKind::DiscreteGpu(i))).collect())
}

#[cfg(not(feature = "wgpu"))]
fn wgpu_devices(_: &[usize]) -> Result<Vec<Device>> {
    Err(DoaeError::BackendMissing { name: "wgpu" })
}

#[cfg(feature = "cuda")]
fn cuda_devices(indices: &[usize]) -> Result<Vec<Device>> {
    Ok(indices.iter().map(|&i| Device::cuda(i)).collect())
}

#[cfg(not(feature = "cuda"))]
fn cuda_devices(_: &[usize]) -> Result<Vec<Device>> {
    Err(DoaeError::BackendMissing { name: "cuda" })
}

/// LibTorch devices, each checked with a one-element tensor made and read back on it, so that a
/// missing CUDA (libtorch_cuda.so not found, no GPU, an index past the last GPU) is an error
/// naming the device instead of a panic inside the first training step.
#[cfg(feature = "tch")]
#[allow(deprecated)] // burn 0.22 marks burn-tch deprecated; it is the GPU build the lent machines can make.
fn tch_devices(indices: &[usize], cuda: bool) -> Result<Vec<Device>> {
    let mut out = Vec::with_capacity(indices.len());
    for &i in indices {
        let (device, name) = if cuda {
            (Device::libtorch_cuda(i), format!("cuda:{i}"))
        } else {
            (Device::libtorch(), "cpu".to_string())
        };
        // tch panics on a LibTorch error; the default hook would print torch's whole report
        // (every dispatch key) before the error below says the same in one line.
        let hook = std::panic::take_hook();
        std::panic::set_hook(Box::new(|_| {}));
        let probe = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let t = burn::tensor::Tensor::<1>::from_data(burn::tensor::TensorData::new(vec![1.0f32], [1]), &device);
            t.into_data().try_into_vec_as::<f32>().ok()
        }));
        std::panic::set_hook(hook);
        match probe {
            Ok(Some(v)) if v == [1.0] => out.push(device),
            Ok(_) => return Err(DoaeError::Config { what: format!("LibTorch device {name} read back a wrong value") }),
            Err(payload) => {
                let text = payload
                    .downcast_ref::<String>()
                    .map(String::as_str)
                    .or_else(|| payload.downcast_ref::<&str>().copied())
                    .unwrap_or("a panic without a message");
                return Err(DoaeError::Config {
                    what: format!(
                        "LibTorch cannot use {name} ({}); the libtorch on LD_LIBRARY_PATH must be a CUDA build with a GPU visible (scripts/build-gpu.sh prints what the binary needs)",
                        first_line(text)
                    ),
                });
            }
        }
    }
    Ok(out)
}

/// The first line of a LibTorch error as tch's panic carries it (after `Torch("`; the rest
/// lists every dispatch key and a C++ trace), at most 300 characters.
#[cfg(feature = "tch")]
fn first_line(text: &str) -> String {
    let text = text.split_once("Torch(\"").map_or(text, |(_, rest)| rest);
    let text = text.split("\\n").next().unwrap_or(text);
    let line = text.lines().next().unwrap_or(text);
    match line.char_indices().nth(300) {
        Some((end, _)) => format!("{}…", &line[..end]),
        None => line.to_string(),
    }
}

#[cfg(not(feature = "tch"))]
fn tch_devices(_: &[usize], _: bool) -> Result<Vec<Device>> {
    Err(DoaeError::BackendMissing { name: "tch" })
}

/// A list of device indices as the CLI takes it: `0,1,2,3` or `0-3`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct DeviceList(pub Vec<usize>);

impl std::str::FromStr for DeviceList {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        parse_device_list(s).map(DeviceList)
    }
}

/// Parses `0,1,2,3` (or `0-3`).
pub fn parse_device_list(s: &str) -> std::result::Result<Vec<usize>, String> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        if let Some((a, b)) = part.split_once('-') {
            let (a, b): (usize, usize) = (
                a.trim().parse().map_err(|_| format!("bad device range `{part}`"))?,
                b.trim().parse().map_err(|_| format!("bad device range `{part}`"))?,
            );
            out.extend(a..=b);
        } else {
            out.push(part.parse().map_err(|_| format!("bad device index `{part}`"))?);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn device_lists_and_backend_names_parse() {
        assert_eq!(parse_device_list("0,1,2,3").unwrap(), vec![0, 1, 2, 3]);
        assert_eq!(parse_device_list("0-2, 5").unwrap(), vec![0, 1, 2, 5]);
        assert!(parse_device_list("x").is_err());
        assert_eq!("CUDA".parse::<BackendKind>().unwrap(), BackendKind::Cuda);
        assert!(devices(BackendKind::Flex, &[0, 1]).is_err());
        assert_eq!("tch".parse::<BackendKind>().unwrap(), BackendKind::Tch);
        assert_eq!("tch:cpu".parse::<BackendKind>().unwrap(), BackendKind::TchCpu);
        assert_eq!(BackendKind::TchCpu.to_string().parse::<BackendKind>().unwrap(), BackendKind::TchCpu);
        assert_eq!(serde_json::to_string(&BackendKind::TchCpu).unwrap(), "\"tch-cpu\"");
        if !is_compiled(BackendKind::Tch) {
            assert!(matches!(devices(BackendKind::Tch, &[0]), Err(DoaeError::BackendMissing { name: "tch" })));
        }
        if !is_compiled(BackendKind::Cuda) {
            assert!(matches!(devices(BackendKind::Cuda, &[0]), Err(DoaeError::BackendMissing { .. })));
        }
    }
}
