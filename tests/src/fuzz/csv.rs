//! Any bytes as a trajectory CSV and as an input CSV (`host::data::csv_file`): nothing
//! panics, and a trajectory that reads has one value per sample in every column, strictly
//! increasing times and only finite values (rates and accelerations derived from the angles
//! included: a non-finite result is an error, never data).

use neurocan_host::data::csv_file;

/// One input (see the module doc); panics where an invariant does not hold.
pub fn run(data: &[u8]) {
    if let Ok(t) = csv_file::read_csv(data) {
        let n = t.time.len();
        assert_eq!(t.input.len(), n);
        assert_eq!(t.q.len(), n);
        assert_eq!(t.qd.len(), n);
        assert_eq!(t.qdd.len(), n);
        assert!(
            t.time.windows(2).all(|w| w[0] < w[1]),
            "times not increasing"
        );
        let finite = |v: &[[f64; 2]]| v.iter().flatten().all(|x| x.is_finite());
        assert!(t.time.iter().chain(&t.input).all(|x| x.is_finite()));
        assert!(
            finite(&t.q) && finite(&t.qd) && finite(&t.qdd),
            "non-finite trajectory"
        );
    }
    if let Ok((time, u, _)) = csv_file::read_input_csv(data) {
        assert_eq!(time.len(), u.len());
        assert!(time.iter().chain(&u).all(|x| x.is_finite()));
    }
}
