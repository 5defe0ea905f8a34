//! The machine a benchmark ran on: what the report prints in its first line.

use serde::{Deserialize, Serialize};

/// Cores, CPU model, memory and kernel, read from the OS.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Machine {
    /// CPUs this process may run on (`nproc`: respects affinity masks and cgroup quotas).
    pub nproc: usize,
    /// Processors listed in /proc/cpuinfo.
    pub cpus_listed: usize,
    /// `model name` of the first processor in /proc/cpuinfo ("unknown" if absent).
    pub cpu_model: String,
    /// MemTotal of /proc/meminfo, GiB.
    pub mem_gib: f64,
    /// /proc/sys/kernel/osrelease.
    pub kernel: String,
    /// libtorch threads of every benchmark process (`--torch-threads`).
    pub torch_threads: i32,
    /// The 1, 5 and 15 minute load averages when the benchmark started (/proc/loadavg): on a
    /// shared machine, how busy the other users kept it.
    pub loadavg_start: String,
}

/// The first three fields of /proc/loadavg ("unknown" if unreadable).
pub fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "unknown".into())
}

impl Machine {
    /// Reads the machine's description; missing files give "unknown" / 0.
    pub fn detect(torch_threads: i32) -> Self {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let cpu_model = cpuinfo
            .lines()
            .find(|l| l.starts_with("model name"))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
            .unwrap_or_else(|| "unknown".into());
        let cpus_listed = cpuinfo
            .lines()
            .filter(|l| l.starts_with("processor"))
            .count();
        let mem_gib = std::fs::read_to_string("/proc/meminfo")
            .unwrap_or_default()
            .lines()
            .find(|l| l.starts_with("MemTotal:"))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|kb| kb.parse::<f64>().ok())
            .map(|kb| kb / (1024.0 * 1024.0))
            .unwrap_or(0.0);
        let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease")
            .map(|s| s.trim().to_string())
            .unwrap_or_else(|_| "unknown".into());
        Self {
            nproc: std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1),
            cpus_listed,
            cpu_model,
            mem_gib,
            kernel,
            torch_threads,
            loadavg_start: loadavg(),
        }
    }

    /// One line: `nproc 2 · Intel(R) Xeon(R) Processor · 23.5 GiB · Linux 6.1 · libtorch threads 1`.
    pub fn line(&self) -> String {
        format!(
            "nproc {} · {} · {:.1} GiB · Linux {} · libtorch threads per process {}",
            self.nproc, self.cpu_model, self.mem_gib, self.kernel, self.torch_threads
        )
    }
}
