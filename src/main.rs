fn main() {
    println!("hairtool");
}
