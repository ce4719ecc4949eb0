//! Parses URDF files given on the command line and prints the error or the TCP at q = 0.
fn main() {
    for a in std::env::args().skip(1) {
        match mpn_sim::Robot::from_urdf_file(std::path::Path::new(&a)) {
            Ok(r) => println!(
                "{a}: ok, TCP at q=0: {:?}",
                r.fk(&[0.0; 6]).translation.vector.as_slice()
            ),
            Err(e) => println!("{a}: {e}"),
        }
    }
}
