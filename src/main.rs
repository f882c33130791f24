fn main() {
    println!("mpmscope");
}
