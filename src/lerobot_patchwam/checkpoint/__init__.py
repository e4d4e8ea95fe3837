"""What a checkpoint is and how it travels: the folder's contents and strict loading, the model card,
and the push to the Hugging Face Hub."""
