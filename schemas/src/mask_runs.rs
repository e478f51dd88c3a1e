//! The run-length codec of object masks (`/sim/object_mask`'s `runs`): row-major run lengths
//! alternating background/object, starting with background. The simulated rig encodes, the
//! analysis decodes; both use this one definition.

/// Run-length encodes a mask: row-major run lengths alternating background/object, starting
/// with background (the first run may be 0).
pub fn encode_mask_runs(mask: &[bool]) -> Vec<u32> {
    let mut runs = Vec::new();
    let mut current = false;
    let mut count: u32 = 0;
    for &m in mask {
        if m == current && count < u32::MAX {
            count += 1;
        } else if m == current {
            // A run longer than u32::MAX: split it with an empty run of the other kind.
            runs.push(count);
            runs.push(0);
            count = 1;
        } else {
            runs.push(count);
            current = m;
            count = 1;
        }
    }
    runs.push(count);
    runs
}

/// Inverse of [`encode_mask_runs`]; returns `None` when the runs do not add up to `len`.
pub fn decode_mask_runs(runs: &[u32], len: usize) -> Option<Vec<bool>> {
    let total: u64 = runs.iter().map(|&r| u64::from(r)).sum();
    if total != len as u64 {
        return None;
    }
    let mut mask = Vec::with_capacity(len);
    let mut value = false;
    for &r in runs {
        mask.resize(mask.len() + r as usize, value);
        value = !value;
    }
    Some(mask)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mask_runs_round_trip() {
        let masks: Vec<Vec<bool>> = vec![
            vec![],
            vec![true],
            vec![false],
            vec![true, true, false, true, false, false, false, true],
            (0..10_000u64)
                .map(|i| (i * 7919 % 13).is_multiple_of(5) || (i / 100) % 3 == 0)
                .collect(),
        ];
        for mask in masks {
            let runs = encode_mask_runs(&mask);
            let total: u64 = runs.iter().map(|&r| u64::from(r)).sum();
            assert_eq!(total, mask.len() as u64);
            if mask.first() == Some(&true) {
                assert_eq!(runs[0], 0);
            }
            assert!(runs.iter().skip(1).all(|&r| r > 0));
            assert_eq!(decode_mask_runs(&runs, mask.len()), Some(mask.clone()));
            assert_eq!(decode_mask_runs(&runs, mask.len() + 1), None);
        }
        assert_eq!(decode_mask_runs(&[3, 2], 4), None);
    }
}
