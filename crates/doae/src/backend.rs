//! Which burn backend and devices a run uses.
//!
//! - `flex` (default, always compiled): burn's pure-Rust CPU backend, multi-threaded (rayon)
//!   and SIMD. One device.
//! - `wgpu` (feature `wgpu`): any GPU through wgpu (Vulkan, Metal, DX12); `--devices i,j`
//!   picks discrete GPUs by index.
//! - `cuda` (feature `cuda`): NVIDIA GPUs by CUDA index.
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
}

impl std::str::FromStr for BackendKind {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "flex" | "cpu" => Ok(Self::Flex),
            "wgpu" => Ok(Self::Wgpu),
            "cuda" => Ok(Self::Cuda),
            other => Err(format!("unknown backend `{other}` (flex, wgpu or cuda)")),
        }
    }
}

impl std::fmt::Display for BackendKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Flex => "flex",
            Self::Wgpu => "wgpu",
            Self::Cuda => "cuda",
        })
    }
}

/// Whether this build has the backend.
pub fn is_compiled(kind: BackendKind) -> bool {
    match kind {
        BackendKind::Flex => true,
        BackendKind::Wgpu => cfg!(feature = "wgpu"),
        BackendKind::Cuda => cfg!(feature = "cuda"),
    }
}

/// The plain (inference) devices for `kind` and the device indices (empty: device 0).
pub fn devices(kind: BackendKind, indices: &[usize]) -> Result<Vec<Device>> {
    let indices: Vec<usize> = if indices.is_empty() { vec![0] } else { indices.to_vec() };
    match kind {
        BackendKind::Flex => {
            if indices.len() > 1 {
                return Err(DoaeError::Config {
                    what: "the flex CPU backend has one device; drop `--devices` or use --backend wgpu/cuda".into(),
                });
            }
            Ok(vec![Device::flex()])
        }
        BackendKind::Wgpu => wgpu_devices(&indices),
        BackendKind::Cuda => cuda_devices(&indices),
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
        if !is_compiled(BackendKind::Cuda) {
            assert!(matches!(devices(BackendKind::Cuda, &[0]), Err(DoaeError::BackendMissing { .. })));
        }
    }
}
