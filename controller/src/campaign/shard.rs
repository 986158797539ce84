//! Slices of a campaign's draws: the `K`-th of `N` disjoint, consecutive slices
//! (`--shard K/N`, [`Shard`]), and the gaps of a partial set of draws ([`missing_ranges`]),
//! which the merge refuses and the energy-matched tuning runs itself.

use super::args::CampaignArgError;
use std::ops::Range;

/// The `index`-th (1-based) of `count` disjoint, consecutive slices of a campaign's draws.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// Which slice, `1..=count`.
    pub index: usize,
    /// How many slices.
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = CampaignArgError;

    /// `K/N` with `1 <= K <= N`.
    fn from_str(s: &str) -> Result<Self, CampaignArgError> {
        let bad = || CampaignArgError::Shard(s.into());
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) = (
            k.trim().parse::<usize>().map_err(|_| bad())?,
            n.trim().parse::<usize>().map_err(|_| bad())?,
        );
        if index == 0 || index > count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }
}

impl Shard {
    /// The draws of this slice out of `draws`: `[(K-1) D / N, K D / N)`, so the N slices are
    /// disjoint, cover every draw and differ in length by at most one.
    pub fn range(&self, draws: usize) -> Range<usize> {
        let at = |k: usize| k * draws / self.count;
        at(self.index - 1)..at(self.index)
    }
}

/// The maximal runs of `None` in `v`, as index ranges.
pub fn missing_ranges<T>(v: &[Option<T>]) -> Vec<Range<usize>> {
    let mut out: Vec<Range<usize>> = Vec::new();
    for (i, x) in v.iter().enumerate() {
        if x.is_some() {
            continue;
        }
        match out.last_mut() {
            Some(r) if r.end == i => r.end = i + 1,
            _ => out.push(i..i + 1),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_are_disjoint_and_cover_every_draw() {
        for draws in [0, 1, 7, 10, 1000] {
            for count in 1..=9 {
                let mut next = 0;
                for index in 1..=count {
                    let r = Shard { index, count }.range(draws);
                    assert_eq!(r.start, next, "{draws} draws, {index}/{count}");
                    assert!(r.len() <= draws / count + 1);
                    next = r.end;
                }
                assert_eq!(next, draws);
            }
        }
        assert_eq!("2/4".parse::<Shard>(), Ok(Shard { index: 2, count: 4 }));
        for bad in ["0/4", "5/4", "4", "a/b", "1/0", ""] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }

    #[test]
    fn missing_ranges_are_maximal_runs() {
        let v = [None, None, Some(1), None, Some(2), None];
        assert_eq!(missing_ranges(&v), vec![0..2, 3..4, 5..6]);
        assert!(missing_ranges(&[Some(0)]).is_empty());
    }
}
