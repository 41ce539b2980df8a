# One auxiliary scene-understanding question and its answer.
string category        # existence | counting | spatial_ref | occlusion | motion | common_sense
string question
string answer
