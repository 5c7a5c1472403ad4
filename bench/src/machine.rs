//! What the numbers were measured on: the CPU (from /proc/cpuinfo), the ISA the binary was
//! compiled for, the load.

use std::fmt::Write as _;

/// The ISA features this binary was compiled for (`cfg!(target_feature)`), in the order printed.
pub fn compiled_isa() -> Vec<(&'static str, bool)> {
    vec![
        ("sse2", cfg!(target_feature = "sse2")),
        ("sse4.2", cfg!(target_feature = "sse4.2")),
        ("avx", cfg!(target_feature = "avx")),
        ("avx2", cfg!(target_feature = "avx2")),
        ("fma", cfg!(target_feature = "fma")),
        ("avx512f", cfg!(target_feature = "avx512f")),
    ]
}

/// Description of the machine: cores, model, relevant CPU flags, compiled ISA.
#[derive(Debug, Clone)]
pub struct Machine {
    pub model: String,
    pub family_model: String,
    pub threads_per_core: usize,
    pub logical_cpus: usize,
    pub available_parallelism: usize,
    pub flags: Vec<String>,
    pub cache: String,
    pub mem_total_gib: f64,
}

const FLAGS_OF_INTEREST: [&str; 9] = [
    "sse4_2", "avx", "avx2", "fma", "f16c", "avx512f", "avx512bw", "avx512vl", "sha_ni",
];

impl Machine {
    pub fn probe() -> Machine {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let field = |name: &str| {
            cpuinfo
                .lines()
                .find(|l| l.starts_with(name))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        };
        let logical_cpus = cpuinfo
            .lines()
            .filter(|l| l.starts_with("processor"))
            .count();
        let all_flags: Vec<String> = field("flags")
            .unwrap_or_default()
            .split_whitespace()
            .map(str::to_string)
            .collect();
        let flags = FLAGS_OF_INTEREST
            .iter()
            .filter(|f| all_flags.iter().any(|g| g == *f))
            .map(|f| f.to_string())
            .collect();
        let meminfo = std::fs::read_to_string("/proc/meminfo").unwrap_or_default();
        let mem_kib: f64 = meminfo
            .lines()
            .find(|l| l.starts_with("MemTotal:"))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(0.0);
        let threads_per_core =
            std::fs::read_to_string("/sys/devices/system/cpu/cpu0/topology/thread_siblings_list")
                .map(|s| siblings(s.trim()))
                .unwrap_or(1);
        Machine {
            family_model: format!(
                "family {} model {}",
                field("cpu family").unwrap_or_default(),
                field("model\t").unwrap_or_default()
            ),
            threads_per_core,
            model: field("model name").unwrap_or_else(|| "unknown".into()),
            logical_cpus,
            available_parallelism: std::thread::available_parallelism().map_or(1, |n| n.get()),
            flags,
            cache: field("cache size").unwrap_or_else(|| "unknown".into()),
            mem_total_gib: mem_kib / (1024.0 * 1024.0),
        }
    }

    pub fn describe(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "  cpu            {} ({}), {} logical CPUs in /proc/cpuinfo ({} thread(s) per core), {} usable by this process, L2 {}",
            self.model,
            self.family_model,
            self.logical_cpus,
            self.threads_per_core,
            self.available_parallelism,
            self.cache
        );
        let absent: Vec<&str> = FLAGS_OF_INTEREST
            .iter()
            .copied()
            .filter(|f| !self.flags.iter().any(|g| g == f))
            .collect();
        let _ = writeln!(
            s,
            "  cpu flags      {}   (absent: {})",
            self.flags.join(" "),
            if absent.is_empty() {
                "none".to_string()
            } else {
                absent.join(" ")
            }
        );
        let isa: Vec<String> = compiled_isa()
            .into_iter()
            .map(|(n, on)| format!("{}{n}", if on { "+" } else { "-" }))
            .collect();
        let _ = writeln!(
            s,
            "  compiled for   {} {}  (cfg!(target_feature); the workspace sets no target-cpu)",
            std::env::consts::ARCH,
            isa.join(" ")
        );
        let _ = writeln!(
            s,
            "  memory         {:.1} GiB total; rayon threads {}; build {}",
            self.mem_total_gib,
            rayon::current_num_threads(),
            if cfg!(debug_assertions) {
                "DEBUG (numbers are not representative: run `make bench`)"
            } else {
                "release"
            }
        );
        s
    }
}

/// The first three fields of /proc/loadavg (1, 5, 15 minutes).
pub fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unavailable".into())
}

/// Number of CPUs in a sysfs CPU list like `0-1,4`.
fn siblings(list: &str) -> usize {
    list.split(',')
        .filter(|p| !p.is_empty())
        .map(|p| match p.split_once('-') {
            Some((a, b)) => match (a.parse::<usize>(), b.parse::<usize>()) {
                (Ok(a), Ok(b)) if b >= a => b - a + 1,
                _ => 1,
            },
            None => 1,
        })
        .sum::<usize>()
        .max(1)
}

#[cfg(test)]
mod tests {
    use super::siblings;

    #[test]
    fn cpu_lists_are_counted() {
        assert_eq!(siblings("0"), 1);
        assert_eq!(siblings("0-1"), 2);
        assert_eq!(siblings("0-1,4"), 3);
        assert_eq!(siblings("0,8"), 2);
        assert_eq!(siblings(""), 1);
    }
}
