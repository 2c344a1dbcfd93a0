//! What the host took from this machine: the `steal` column of `/proc/stat`, time the
//! hypervisor ran something else while this VM's CPUs had work. Every timing this project
//! reports carries it, because on a shared VM a latency figure means little without it.

/// The aggregate CPU times of `/proc/stat`'s first line, in clock ticks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CpuTimes {
    /// user + nice + system + idle + iowait + irq + softirq + steal (guest time is inside
    /// user), ticks.
    pub total: u64,
    /// steal, ticks.
    pub steal: u64,
}

impl CpuTimes {
    /// Parses the aggregate `cpu` line (the first of `/proc/stat`). `None` when the text has
    /// no such line or it has fewer than the eight fields up to steal (kernels before 2.6.11).
    pub fn parse(stat: &str) -> Option<Self> {
        let line = stat.lines().find(|l| l.starts_with("cpu "))?;
        let f: Vec<u64> = line
            .split_ascii_whitespace()
            .skip(1)
            .take(8)
            .map(|x| x.parse().ok())
            .collect::<Option<_>>()?;
        if f.len() < 8 {
            return None;
        }
        Some(Self {
            total: f.iter().sum(),
            steal: f[7],
        })
    }

    /// The times now; `None` where `/proc/stat` is unreadable.
    pub fn now() -> Option<Self> {
        Self::parse(&std::fs::read_to_string("/proc/stat").ok()?)
    }

    /// The share of all CPU time from `self` to `later` that was stolen, percent; `None` when no
    /// tick passed between them.
    pub fn steal_percent(&self, later: &Self) -> Option<f64> {
        let dt = later.total.checked_sub(self.total)?;
        let ds = later.steal.checked_sub(self.steal)?;
        (dt > 0).then(|| ds as f64 / dt as f64 * 100.0)
    }

    /// The steal share from `self` until now.
    pub fn steal_percent_since(&self) -> Option<f64> {
        self.steal_percent(&Self::now()?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steal_is_the_share_of_the_eighth_field_in_the_total() {
        let a =
            CpuTimes::parse("cpu  100 0 50 800 10 0 0 40 7 0\ncpu0 1 2 3 4 5 6 7 8 9 0\n").unwrap();
        assert_eq!(
            a,
            CpuTimes {
                total: 1000,
                steal: 40
            }
        );
        let b = CpuTimes::parse("cpu  150 0 60 970 10 0 0 60 9 0\n").unwrap();
        // 250 ticks passed, 20 of them stolen.
        assert_eq!(a.steal_percent(&b), Some(8.0));
        assert_eq!(a.steal_percent(&a), None);
        // Time never runs backwards: a counter going down (another boot) gives nothing.
        assert_eq!(b.steal_percent(&a), None);
    }

    #[test]
    fn a_stat_without_steal_or_with_garbage_is_none() {
        assert_eq!(CpuTimes::parse("cpu  1 2 3 4 5 6 7\n"), None);
        assert_eq!(CpuTimes::parse("cpu  1 2 x 4 5 6 7 8\n"), None);
        assert_eq!(CpuTimes::parse("intr 5\n"), None);
        assert_eq!(CpuTimes::parse(""), None);
    }

    #[test]
    fn this_machine_has_a_readable_stat() {
        let a = CpuTimes::now().expect("/proc/stat");
        assert!(a.steal <= a.total);
    }
}
