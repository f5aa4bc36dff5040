"""What the bench's command lines share: argparse types with one-line errors (arg_types)
and the rules of a run's output folder (output_folder)."""
