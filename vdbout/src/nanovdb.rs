pub fn encode(_f: &crate::Frame<'_>, _o: &mut Vec<u8>) -> Result<(usize, u64), crate::Error> {
    Err(crate::Error::input("todo"))
}
