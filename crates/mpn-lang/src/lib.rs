//! Language: GloVe word vectors, tokenizer and the n-gram CNN sentence encoder.
